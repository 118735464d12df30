<?xml version="1.0"?>
<!--
  A three-link planar arm: thin uniform rods of lengths 1, 0.8, 0.6 m and masses 1, 0.8, 0.5 kg,
  centre of mass at half length, inertia m l²/12 about the centre of mass.

  Conventions as in two_link_arm.urdf: motion in the world x-y plane, joints about +z, q = 0
  along +x, gravity along -y (set by the model). The last link's length is the distance to the
  fixed, massless tip frame `tool`.
-->
<robot name="three_link_arm">
  <link name="base_link"/>

  <joint name="shoulder" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="link1">
    <inertial>
      <origin xyz="0.5 0 0" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.08333333333333333" iyz="0" izz="0.08333333333333333"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.04" length="1"/>
      </geometry>
    </visual>
  </link>

  <joint name="elbow" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="1 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="link2">
    <inertial>
      <origin xyz="0.4 0 0" rpy="0 0 0"/>
      <mass value="0.8"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.04266666666666668" iyz="0" izz="0.04266666666666668"/>
    </inertial>
    <visual>
      <origin xyz="0.4 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.035" length="0.8"/>
      </geometry>
    </visual>
  </link>

  <joint name="wrist" type="continuous">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.8 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="link3">
    <inertial>
      <origin xyz="0.3 0 0" rpy="0 0 0"/>
      <mass value="0.5"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.015" iyz="0" izz="0.015"/>
    </inertial>
    <visual>
      <origin xyz="0.3 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.03" length="0.6"/>
      </geometry>
    </visual>
  </link>

  <joint name="tool_mount" type="fixed">
    <parent link="link3"/>
    <child link="tool"/>
    <origin xyz="0.6 0 0" rpy="0 0 0"/>
  </joint>

  <link name="tool"/>
</robot>

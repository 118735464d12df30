<?xml version="1.0"?>
<!--
  The two-link arm of the thesis (Appendix A.2 with the reference code's inertia): two thin
  uniform rods, l = 1 m and m = 1 kg each, centre of mass at half length, inertia m l²/12 about
  the centre of mass.

  Conventions (those of oclab's UrdfArm): the arm moves in the world x-y plane, both joints turn
  about +z, q = 0 points along +x and q1 = π/2 points straight up (+y); gravity acts along -y and
  is set by the model, not by this file. The last link's length is the <cylinder length> of its
  visual geometry.
-->
<robot name="two_link_arm">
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
      <!-- thin rod along x: m l²/12 about y and z, nothing about its own axis -->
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
</robot>

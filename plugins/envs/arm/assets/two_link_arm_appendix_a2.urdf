<?xml version="1.0"?>
<!--
  The two-link arm of thesis Appendix A.2 as chapter 2 uses it: l = 1 m, m = 1 kg, centre of
  mass at half length (r = 0.5 m) and inertia I = 0.5 kg·m² about the centre of mass, for each
  link (the chapter-3 reference code's arm, two_link_arm.urdf, has thin rods, I = m l²/12).

  Conventions (those of oclab's UrdfArm): the arm moves in the world x-y plane, both joints turn
  about +z, q = 0 points along +x and q1 = π/2 points straight up (+y); gravity acts along -y and
  is set by the model, not by this file. The last link's length is the <cylinder length> of its
  visual geometry.
-->
<robot name="two_link_arm_appendix_a2">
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
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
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
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.5" iyz="0" izz="0.5"/>
    </inertial>
    <visual>
      <origin xyz="0.5 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.04" length="1"/>
      </geometry>
    </visual>
  </link>
</robot>

<?xml version="1.0"?>
<!--
  A planar three-segment human for squats (thesis §2.6, eq. 2.108): shank (ankle to knee),
  thigh (knee to hip) and head-arms-trunk (HAT, hip to shoulder), both legs lumped into one.
  The thesis's anthropometric tables [60, 65] are not given; these are Winter's (Biomechanics
  and Motor Control of Human Movement, table 4.1) for a 75 kg, 1.75 m person:

    segment  length       mass               COM from the lower joint   radius of gyration
    shank    0.246 H      2 × 0.0465 M       0.567 of the length        0.302 of the length
    thigh    0.245 H      2 × 0.100 M        0.567 of the length        0.323 of the length
    HAT      0.288 H      0.678 M            0.626 of the length        0.496 of the length

  (the feet, 2 × 0.0145 M, rest on the floor and are not modelled). Inertias are about the
  centre of mass, m (ρ L)². Conventions as in two_link_arm.urdf: motion in the world x–y
  plane (x forward, y up), joints about +z, angles relative to the previous segment and the
  ankle's from the floor, so standing is q = [π/2, 0, 0]; gravity along −y is set by the model.
  The HAT's length is the distance to the fixed, massless tip frame `shoulder`.
-->
<robot name="squat_human">
  <link name="floor"/>

  <joint name="ankle" type="continuous">
    <parent link="floor"/>
    <child link="shank"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="shank">
    <inertial>
      <origin xyz="0.2440935 0 0" rpy="0 0 0"/>
      <mass value="6.975"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.11789744934397497" iyz="0" izz="0.11789744934397497"/>
    </inertial>
    <visual>
      <origin xyz="0.21525 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.05" length="0.4305"/>
      </geometry>
    </visual>
  </link>

  <joint name="knee" type="continuous">
    <parent link="shank"/>
    <child link="thigh"/>
    <origin xyz="0.4305 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="thigh">
    <inertial>
      <origin xyz="0.24310125 0 0" rpy="0 0 0"/>
      <mass value="15"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0.28767662158593754" iyz="0" izz="0.28767662158593754"/>
    </inertial>
    <visual>
      <origin xyz="0.214375 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.07" length="0.42875"/>
      </geometry>
    </visual>
  </link>

  <joint name="hip" type="continuous">
    <parent link="thigh"/>
    <child link="hat"/>
    <origin xyz="0.42875 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
  </joint>

  <link name="hat">
    <inertial>
      <origin xyz="0.315504 0 0" rpy="0 0 0"/>
      <mass value="50.85"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="3.1777182130176005" iyz="0" izz="3.1777182130176005"/>
    </inertial>
    <visual>
      <origin xyz="0.252 0 0" rpy="0 1.5707963267948966 0"/>
      <geometry>
        <cylinder radius="0.12" length="0.504"/>
      </geometry>
    </visual>
  </link>

  <joint name="shoulder_frame" type="fixed">
    <parent link="hat"/>
    <child link="shoulder"/>
    <origin xyz="0.504 0 0" rpy="0 0 0"/>
  </joint>

  <link name="shoulder"/>
</robot>

<?xml version="1.0"?>
<!-- The armrt two-link arm (src/math/urdf.rs): joint angles from the vertical, the plane of docs/model.md is x-z, z up. -->
<robot name="armrt_two_link_arm">
  <link name="base_link">
    <visual>
      <geometry><box size="0.1 0.1 0.04"/></geometry>
      <material name="base"><color rgba="0.2 0.2 0.2 1"/></material>
    </visual>
  </link>
  <link name="link1">
    <visual>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="1"/></geometry>
      <material name="rod"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="link1_mass"><color rgba="0.85 0.33 0.1 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/>
    </inertial>
  </link>
  <link name="link2">
    <visual>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <geometry><cylinder radius="0.02" length="1"/></geometry>
      <material name="rod"><color rgba="0.6 0.6 0.65 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <geometry><sphere radius="0.08"/></geometry>
      <material name="link2_mass"><color rgba="0.1 0.45 0.85 1"/></material>
    </visual>
    <inertial>
      <origin xyz="0 0 1" rpy="0 0 0"/>
      <mass value="1"/>
      <inertia ixx="1e-9" ixy="0" ixz="0" iyy="1e-9" iyz="0" izz="1e-9"/>
    </inertial>
  </link>
  <link name="tip"/>
  <joint name="joint1" type="continuous">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="joint2" type="continuous">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0 0 1" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <joint name="tip_joint" type="fixed">
    <parent link="link2"/>
    <child link="tip"/>
    <origin xyz="0 0 1" rpy="0 0 0"/>
  </joint>
</robot>

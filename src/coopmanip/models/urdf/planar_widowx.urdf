<?xml version="1.0"?>
<robot name="planar_widowx">
  <link name="base_link"/>
  <joint name="joint1" type="revolute">
    <parent link="base_link"/>
    <child link="link1"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1" upper="3.1" effort="3.0" velocity="6.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link1">
    <inertial>
      <origin xyz="0.117612944444 0 -0.0395846898148" rpy="0 0 0"/>
      <mass value="0.216"/>
      <inertia ixx="2.78499531537e-05" ixy="0" ixz="8.24498995413e-05" iyy="0.000411004832543" iyz="0" izz="0.000383254879389"/>
    </inertial>
    <visual>
      <origin xyz="0.070962 0 -0.0238835" rpy="0 0.324658438 0"/>
      <geometry><box size="0.149746813 0.03 0.03"/></geometry>
      <material name="widowx_link"><color rgba="0.15 0.15 0.17 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.57079632679 0 0"/>
      <geometry><cylinder radius="0.022" length="0.045"/></geometry>
      <material name="widowx_servo"><color rgba="0.55 0.55 0.6 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.070962 0 -0.0238835" rpy="0 0.324658438 0"/>
      <geometry><box size="0.149746813 0.03 0.03"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0" rpy="1.57079632679 0 0"/>
      <geometry><cylinder radius="0.022" length="0.045"/></geometry>
    </collision>
  </link>
  <joint name="joint2" type="revolute">
    <parent link="link1"/>
    <child link="link2"/>
    <origin xyz="0.141924 0 -0.047767" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1" upper="3.1" effort="1.25" velocity="6.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link2">
    <inertial>
      <origin xyz="0.111947256944 0 0" rpy="0 0 0"/>
      <mass value="0.144"/>
      <inertia ixx="1e-07" ixy="0" ixz="0" iyy="0.00027985870575" iyz="0" izz="0.00027985870575"/>
    </inertial>
    <visual>
      <origin xyz="0.071015 0 0" rpy="0 -0 0"/>
      <geometry><box size="0.14203 0.03 0.03"/></geometry>
      <material name="widowx_link"><color rgba="0.15 0.15 0.17 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.57079632679 0 0"/>
      <geometry><cylinder radius="0.022" length="0.045"/></geometry>
      <material name="widowx_servo"><color rgba="0.55 0.55 0.6 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.071015 0 0" rpy="0 -0 0"/>
      <geometry><box size="0.14203 0.03 0.03"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0" rpy="1.57079632679 0 0"/>
      <geometry><cylinder radius="0.022" length="0.045"/></geometry>
    </collision>
  </link>
  <joint name="joint3" type="revolute">
    <parent link="link2"/>
    <child link="link3"/>
    <origin xyz="0.14203 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
    <limit lower="-3.1" upper="3.1" effort="1.25" velocity="6.0"/>
    <dynamics damping="0" friction="0"/>
  </joint>
  <link name="link3">
    <inertial>
      <origin xyz="0.07518 0 0" rpy="0 0 0"/>
      <mass value="0.176"/>
      <inertia ixx="1e-07" ixy="0" ixz="0" iyy="0.0003315859008" iyz="0" izz="0.0003315859008"/>
    </inertial>
    <visual>
      <origin xyz="0.07518 0 0" rpy="0 -0 0"/>
      <geometry><box size="0.15036 0.03 0.03"/></geometry>
      <material name="widowx_link"><color rgba="0.15 0.15 0.17 1"/></material>
    </visual>
    <visual>
      <origin xyz="0 0 0" rpy="1.57079632679 0 0"/>
      <geometry><cylinder radius="0.022" length="0.045"/></geometry>
      <material name="widowx_servo"><color rgba="0.55 0.55 0.6 1"/></material>
    </visual>
    <visual>
      <origin xyz="0.15536 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.045 0.015"/></geometry>
      <material name="widowx_gripper"><color rgba="0.75 0.75 0.78 1"/></material>
    </visual>
    <collision>
      <origin xyz="0.07518 0 0" rpy="0 -0 0"/>
      <geometry><box size="0.15036 0.03 0.03"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0" rpy="1.57079632679 0 0"/>
      <geometry><cylinder radius="0.022" length="0.045"/></geometry>
    </collision>
    <collision>
      <origin xyz="0.15536 0 0" rpy="0 0 0"/>
      <geometry><box size="0.01 0.045 0.015"/></geometry>
    </collision>
  </link>
  <joint name="ee_joint" type="fixed">
    <parent link="link3"/>
    <child link="ee"/>
    <origin xyz="0.16036 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>
</robot>

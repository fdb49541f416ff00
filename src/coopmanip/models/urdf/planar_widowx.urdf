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
  </link>
  <joint name="ee_joint" type="fixed">
    <parent link="link3"/>
    <child link="ee"/>
    <origin xyz="0.16036 0 0" rpy="0 0 0"/>
  </joint>
  <link name="ee"/>
</robot>

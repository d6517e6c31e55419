<?xml version="1.0"?>
<robot name="xacro_include" xmlns:xacro="http://www.ros.org/wiki/xacro">
  <link name="world"/>
  <link name="cart_link">
    <inertial>
      <mass value="1.0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="pole_link">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="0.1"/>
      <inertia ixx="1e-4" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-6"/>
    </inertial>
  </link>
  <xacro:include filename="$(find corpus_description)/urdf/common.xacro"/>
  <joint name="cart" type="prismatic">
    <parent link="world"/>
    <child link="cart_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="20" velocity="5"/>
  </joint>
  <joint name="pole" type="continuous">
    <parent link="cart_link"/>
    <child link="pole_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>
  <transmission name="cart_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="cart"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="cart_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>

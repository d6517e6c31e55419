<?xml version="1.0"?>
<!-- A CAD-like export of an inertia-wheel pendulum: the pendulum's centre of mass sits 48 um
     off the vertical through its pivot, the wheel's 48 um off its own axis (x = 4.8e-05). -->
<robot name="cad_inertia_wheel_pendulum">
  <link name="world">
    <visual name="base">
      <geometry>
        <box size="0.1 0.1 0.3"/>
      </geometry>
      <origin xyz="0.0 -0.08 -0.15" rpy="0.0 -0.0 0.0"/>
      <material name="steel">
        <color rgba="0.55 0.57 0.6 1.0"/>
      </material>
    </visual>
  </link>
  <link name="pendulum_link">
    <inertial>
      <origin xyz="4.8e-05 0.0 0.15" rpy="0.0 -0.0 0.0"/>
      <mass value="0.2"/>
      <inertia ixx="0.0015" ixy="0.0" ixz="0.0" iyy="0.0015" iyz="0.0" izz="0.0"/>
    </inertial>
    <visual name="pendulum_rod">
      <geometry>
        <box size="0.03 0.02 0.3"/>
      </geometry>
      <origin xyz="0.0 0.0 0.15" rpy="0.0 -0.0 0.0"/>
      <material name="dark">
        <color rgba="0.2 0.2 0.22 1.0"/>
      </material>
    </visual>
  </link>
  <link name="wheel_link">
    <inertial>
      <origin xyz="4.8e-05 0.0 0.0" rpy="0.0 -0.0 0.0"/>
      <mass value="0.3"/>
      <inertia ixx="0.00048" ixy="0.0" ixz="0.0" iyy="0.00096" iyz="0.0" izz="0.00048"/>
    </inertial>
    <visual name="wheel_disc">
      <geometry>
        <cylinder radius="0.08" length="0.01"/>
      </geometry>
      <origin xyz="0.0 0.02 0.0" rpy="1.5707963267948966 0.0 0.0"/>
      <material name="blue">
        <color rgba="0.15 0.35 0.75 1.0"/>
      </material>
    </visual>
    <visual name="wheel_marker">
      <geometry>
        <box size="0.02 0.012 0.08"/>
      </geometry>
      <origin xyz="0.0 0.02 0.04" rpy="0.0 -0.0 0.0"/>
      <material name="orange">
        <color rgba="0.95 0.5 0.1 1.0"/>
      </material>
    </visual>
  </link>
  <joint name="pendulum" type="continuous">
    <parent link="world"/>
    <child link="pendulum_link"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit effort="0.0" velocity="100.0"/>
  </joint>
  <joint name="wheel" type="continuous">
    <parent link="pendulum_link"/>
    <child link="wheel_link"/>
    <origin xyz="0.0 0.0 0.3" rpy="0.0 -0.0 0.0"/>
    <axis xyz="0.0 1.0 0.0"/>
    <limit effort="1000.0" velocity="100.0"/>
  </joint>
  <transmission name="wheel_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wheel">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="wheel_motor">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>1.0</mechanicalReduction>
    </actuator>
  </transmission>
</robot>

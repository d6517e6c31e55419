<?xml version="1.0" encoding="utf-8"?>
<!-- Style: a SolidWorks export (sw_urdf_exporter) of a reaction-wheel (inertia-wheel)
     pendulum: "base_link" as the root, 15-digit E-notation numbers, <material name="">,
     a <collision> beside each <visual>, <limit> on continuous joints.
     Quirks: <material> elements with an empty name; CAD offsets of 1e-17 m on the wheel's
     centre of mass; the pendulum joint's frame rotated by rpy "1.5707963 -1.5707963 0" (pitch
     rounded 2.7e-8 short of pi/2: the pendulum hangs at +2.68e-8 and its upright equilibrium
     is pi + 2.68e-8, off pi by ~2.6e-8 rad); the wheel joint "wheel_joint" carries the motor's
     effort limit of 1 N m (velocity 100 rad/s); the pendulum joint placeholder effort 0 and
     velocity 0. No mesh files.
     Written for pidpbc_pin's tests in this style; not a copy of any published file. -->
<robot name="rwp_description">
  <link name="base_link">
    <inertial>
      <origin xyz="0 -0.02 -0.1" rpy="0 0 0" />
      <mass value="2.4" />
      <inertia ixx="0.00888" ixy="0" ixz="0" iyy="0.00488" iyz="0" izz="0.00464" />
    </inertial>
    <visual>
      <origin xyz="0 -0.02 -0.1" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.04 0.2" />
      </geometry>
      <material name="">
        <color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 -0.02 -0.1" rpy="0 0 0" />
      <geometry>
        <box size="0.1 0.04 0.2" />
      </geometry>
    </collision>
  </link>
  <link name="pendulum_link">
    <inertial>
      <origin xyz="-0.15 -6.93889390390723E-18 0.01" rpy="0 0 0" />
      <mass value="0.2" />
      <inertia ixx="2.16666666666667E-05" ixy="0" ixz="0" iyy="0.00151666666666667" iyz="0" izz="0.00150833333333333" />
    </inertial>
    <visual>
      <origin xyz="-0.15 0 0.01" rpy="0 0 0" />
      <geometry>
        <box size="0.3 0.03 0.01" />
      </geometry>
      <material name="">
        <color rgba="0.250980392156863 0.250980392156863 0.250980392156863 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="-0.15 0 0.01" rpy="0 0 0" />
      <geometry>
        <box size="0.3 0.03 0.01" />
      </geometry>
    </collision>
  </link>
  <joint name="pendulum_joint" type="continuous">
    <origin xyz="0 0 0" rpy="1.5707963 -1.5707963 0" />
    <parent link="base_link" />
    <child link="pendulum_link" />
    <axis xyz="0 0 1" />
    <limit effort="0" velocity="0" />
  </joint>
  <link name="wheel_link">
    <inertial>
      <origin xyz="1.38777878078145E-17 -2.77555756156289E-17 0.02" rpy="0 0 0" />
      <mass value="0.3" />
      <inertia ixx="0.000482500000000001" ixy="0" ixz="0" iyy="0.000482500000000001" iyz="0" izz="0.000960000000000002" />
    </inertial>
    <visual>
      <origin xyz="0 0 0.02" rpy="0 0 0" />
      <geometry>
        <cylinder length="0.01" radius="0.08" />
      </geometry>
      <material name="">
        <color rgba="0.898039215686275 0.917647058823529 0.929411764705882 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0.02" rpy="0 0 0" />
      <geometry>
        <cylinder length="0.01" radius="0.08" />
      </geometry>
    </collision>
  </link>
  <joint name="wheel_joint" type="continuous">
    <origin xyz="-0.3 0 0" rpy="0 0 0" />
    <parent link="pendulum_link" />
    <child link="wheel_link" />
    <axis xyz="0 0 1" />
    <limit effort="1" velocity="100" />
  </joint>
  <transmission name="wheel_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="wheel_joint">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
    </joint>
    <actuator name="wheel_motor">
      <hardwareInterface>hardware_interface/EffortJointInterface</hardwareInterface>
      <mechanicalReduction>1</mechanicalReduction>
    </actuator>
  </transmission>
</robot>

<?xml version="1.0" encoding="utf-8"?>
<!-- Style: a SolidWorks export (sw_urdf_exporter): "base_link" as the root, inertial origins
     and moments printed with 15 significant digits in E notation, <material name="">, a
     <collision> beside each <visual>.
     Quirks: <material> elements with an empty name; CAD offsets of 1e-17 to 1e-9 on the
     inertial origins; the pole joint's frame rotated by rpy "1.5707963 -1.5707963 0" (pitch
     rounded 2.7e-8 short of pi/2, so the pole hangs at +2.68e-8 and is upright at pi + 2.68e-8);
     a +-150 m rail (lower/upper -150/150) with placeholder effort 1000 N and velocity 100;
     a continuous pole joint with placeholder effort 0 and velocity 0. No mesh files.
     Written for pidpbc_pin's tests in this style; not a copy of any published file. -->
<robot name="cartpole_description">
  <link name="base_link">
    <inertial>
      <origin xyz="-1.11022302462516E-16 0 -0.0250000000000001" rpy="0 0 0" />
      <mass value="12.5663706143592" />
      <inertia ixx="0.00314159265358979" ixy="0" ixz="0" iyy="94.2477796076938" iyz="0" izz="94.2477796076938" />
    </inertial>
    <visual>
      <origin xyz="0 0 -0.025" rpy="0 0 0" />
      <geometry>
        <box size="300 0.05 0.05" />
      </geometry>
      <material name="">
        <color rgba="0.792156862745098 0.819607843137255 0.933333333333333 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 -0.025" rpy="0 0 0" />
      <geometry>
        <box size="300 0.05 0.05" />
      </geometry>
    </collision>
  </link>
  <link name="cart_link">
    <inertial>
      <origin xyz="3.46944695195361E-18 -2.77555756156289E-17 1.2E-09" rpy="0 0 0" />
      <mass value="1.49999999999999" />
      <inertia ixx="0.00312500000000001" ixy="-4.33680868994202E-19" ixz="1.0842021724855E-19" iyy="0.00812499999999999" iyz="0" izz="0.0100000000000001" />
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.25 0.15 0.1" />
      </geometry>
      <material name="">
        <color rgba="0.250980392156863 0.250980392156863 0.250980392156863 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0" />
      <geometry>
        <box size="0.25 0.15 0.1" />
      </geometry>
    </collision>
  </link>
  <joint name="cart_joint" type="prismatic">
    <origin xyz="0 0 0.05" rpy="0 0 0" />
    <parent link="base_link" />
    <child link="cart_link" />
    <axis xyz="1 0 0" />
    <limit lower="-150" upper="150" effort="1000" velocity="100" />
  </joint>
  <link name="pole_link">
    <inertial>
      <origin xyz="-0.25 4.16333634234434E-17 -1.0E-09" rpy="0 0 0" />
      <mass value="0.300000000000001" />
      <inertia ixx="1.5E-06" ixy="0" ixz="0" iyy="0.00625000000000002" iyz="-1.2E-20" izz="0.00625000000000002" />
    </inertial>
    <visual>
      <origin xyz="-0.25 0 0" rpy="0 1.5707963267949 0" />
      <geometry>
        <cylinder length="0.5" radius="0.01" />
      </geometry>
      <material name="">
        <color rgba="0.898039215686275 0.917647058823529 0.929411764705882 1" />
      </material>
    </visual>
    <collision>
      <origin xyz="-0.25 0 0" rpy="0 1.5707963267949 0" />
      <geometry>
        <cylinder length="0.5" radius="0.01" />
      </geometry>
    </collision>
  </link>
  <joint name="pole_joint" type="continuous">
    <origin xyz="0 0 0.05" rpy="1.5707963 -1.5707963 0" />
    <parent link="cart_link" />
    <child link="pole_link" />
    <axis xyz="0 0 1" />
    <limit effort="0" velocity="0" />
  </joint>
</robot>

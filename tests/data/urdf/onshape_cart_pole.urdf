<?xml version="1.0"?>
<!-- Style: an Onshape export (onshape-to-robot): every joint turns or slides about its own z
     axis, so the frames carry rotations printed with 4-7 digits; parts are named as in the
     CAD assembly; <joint_properties> stays in the file.
     Quirks: CAD offsets on the inertial origins (1e-9 m, 1e-10 m), rpy rounded to 1.5708 and
     1.570799 (the net pitch of the pole's axis is 1e-6 rad: the pole hangs at +9.97e-7 and is
     upright at pi + 9.97e-7, not pi), placeholder limits: the rail lower/upper +-1e10 m with effort and
     velocity 1e10, the pole joint a "revolute" with lower/upper +-1e10 rad and effort 0,
     velocity 0. No mesh files (visuals are primitives) so the corpus stands alone.
     Written for pidpbc_pin's tests in this style; not a copy of any published file. -->
<robot name="onshape_cart_pole">
  <link name="rail">
    <visual>
      <origin xyz="0 0 -0.02" rpy="0 -0 0"/>
      <geometry>
        <box size="3 0.04 0.04"/>
      </geometry>
      <material name="rail_material">
        <color rgba="0.615686 0.811765 0.929412 1.0"/>
      </material>
    </visual>
    <inertial>
      <origin xyz="-1.21e-09 3.4e-10 -0.02" rpy="0 0 0"/>
      <mass value="4.7712"/>
      <inertia ixx="0.0012723" ixy="0" ixz="0" iyy="3.5790" iyz="0" izz="3.5790"/>
    </inertial>
  </link>
  <link name="cart">
    <visual>
      <origin xyz="0 0 0" rpy="0 -1.5708 0"/>
      <geometry>
        <box size="0.2 0.12 0.08"/>
      </geometry>
      <material name="cart_material">
        <color rgba="0.301961 0.301961 0.301961 1.0"/>
      </material>
    </visual>
    <inertial>
      <origin xyz="2.3e-09 -1.1e-09 4.0e-10" rpy="0 0 0"/>
      <mass value="2.0312"/>
      <inertia ixx="0.0043330" ixy="1.2e-12" ixz="-3.1e-12" iyy="0.0092431" iyz="0" izz="0.0065000"/>
    </inertial>
  </link>
  <link name="pole">
    <visual>
      <origin xyz="0 -0.3 0" rpy="1.5708 -0 0"/>
      <geometry>
        <cylinder length="0.6" radius="0.008"/>
      </geometry>
      <material name="pole_material">
        <color rgba="0.917647 0.917647 0.917647 1.0"/>
      </material>
    </visual>
    <inertial>
      <origin xyz="1.0e-09 -0.3 -2.0e-10" rpy="0 0 0"/>
      <mass value="0.2437"/>
      <inertia ixx="0.0073150" ixy="-4.1e-13" ixz="0" iyy="7.8e-06" iyz="2.2e-13" izz="0.0073150"/>
    </inertial>
  </link>
  <joint name="slider" type="prismatic">
    <origin xyz="0 0 0.04" rpy="0 1.5708 0"/>
    <parent link="rail"/>
    <child link="cart"/>
    <axis xyz="0 0 1"/>
    <limit effort="1e10" velocity="1e10" lower="-1e10" upper="1e10"/>
    <joint_properties friction="0.0"/>
  </joint>
  <joint name="hinge" type="revolute">
    <origin xyz="-0.05 0 0" rpy="1.5708 -1.570799 0"/>
    <parent link="cart"/>
    <child link="pole"/>
    <axis xyz="0 0 1"/>
    <limit effort="0" velocity="0" lower="-1e10" upper="1e10"/>
    <joint_properties friction="0.0"/>
  </joint>
</robot>

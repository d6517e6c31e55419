<?xml version="1.0" ?>
<!-- Style: an OCS2-style planar cart-pole (a model written by hand for an MPC benchmark):
     camelCase link names, a fixed slide bar under an explicit "world" link, the inertia of
     every moving body given only for the axis that moves.
     Quirks: the unused inertia axes break the triangle inequality: the cart has
     ixx = iyy = 1e-6 and izz = 0.1 (it only slides along x), the pole ixx = 1e-6, iyy = 0.0083,
     izz = 0.5 (it only turns about y), principal moments no rigid body has; motion only in the
     x-z plane. Cart 2 kg on a +-15 m rail (effort 1000 N), pole 0.2 kg, COM 0.5 m above the
     pivot (upright at 0).
     Written for pidpbc_pin's tests in this style; not a copy of any published file. -->
<robot name="planarCartpole">
  <link name="world"/>
  <link name="slideBar">
    <visual>
      <geometry>
        <box size="30 0.05 0.05"/>
      </geometry>
      <origin xyz="0 0 0"/>
      <material name="green">
        <color rgba="0 0.8 0 1"/>
      </material>
    </visual>
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="worldToSlideBar" type="fixed">
    <parent link="world"/>
    <child link="slideBar"/>
    <origin xyz="0 0 1"/>
  </joint>
  <link name="cart">
    <visual>
      <geometry>
        <box size="0.5 0.5 0.2"/>
      </geometry>
      <origin xyz="0 0 0"/>
      <material name="blue">
        <color rgba="0 0 0.8 1"/>
      </material>
    </visual>
    <inertial>
      <mass value="2.0"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="1e-06" iyz="0" izz="0.1"/>
    </inertial>
  </link>
  <joint name="slideBarToCart" type="prismatic">
    <axis xyz="1 0 0"/>
    <origin xyz="0 0 0"/>
    <parent link="slideBar"/>
    <child link="cart"/>
    <limit effort="1000.0" lower="-15" upper="15" velocity="30"/>
  </joint>
  <link name="pole">
    <visual>
      <geometry>
        <box size="0.05 0.05 1.0"/>
      </geometry>
      <origin xyz="0 0 0.5"/>
      <material name="white">
        <color rgba="1 1 1 1"/>
      </material>
    </visual>
    <inertial>
      <origin xyz="0 0 0.5"/>
      <mass value="0.2"/>
      <inertia ixx="1e-06" ixy="0" ixz="0" iyy="0.0083" iyz="0" izz="0.5"/>
    </inertial>
  </link>
  <joint name="cartToPole" type="continuous">
    <axis xyz="0 1 0"/>
    <origin xyz="0 0 0"/>
    <parent link="cart"/>
    <child link="pole"/>
  </joint>
</robot>

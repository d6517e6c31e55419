<?xml version="1.0" ?>
<!-- Style: OCS2-style hand-written model (as its ballbot's, whose joints carry negative
     placeholder limits), here on a fixed-base cart-pole that is in the class.
     Quirks: the pole joint's velocity="-1" (a placeholder for "no limit");
     products of inertia written out as zeros. Cart 1.5 kg on a +-2 m rail, pole 0.25 kg, COM 0.4 m above the pivot (upright at 0).
     Written for pidpbc_pin's tests in this style; not a copy of any published file. -->
<robot name="cartpole_negative_velocity">
  <link name="world"/>
  <link name="cart">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="1.5"/>
      <inertia ixx="0.003" ixy="0" ixz="0" iyy="0.005" iyz="0" izz="0.005"/>
    </inertial>
  </link>
  <joint name="cartJoint" type="prismatic">
    <parent link="world"/>
    <child link="cart"/>
    <axis xyz="1 0 0"/>
    <limit effort="40" lower="-2" upper="2" velocity="10"/>
  </joint>
  <link name="pole">
    <inertial>
      <origin xyz="0 0 0.4"/>
      <mass value="0.25"/>
      <inertia ixx="0.0133" ixy="0" ixz="0" iyy="0.0133" iyz="0" izz="2e-05"/>
    </inertial>
  </link>
  <joint name="poleJoint" type="revolute">
    <parent link="cart"/>
    <child link="pole"/>
    <axis xyz="0 1 0"/>
    <limit effort="0" velocity="-1" lower="-3.14159" upper="3.14159"/>
  </joint>
</robot>

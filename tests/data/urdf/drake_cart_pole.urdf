<?xml version="1.0"?>
<!-- Style: a Drake-flavoured cart-pole, as the underactuated-robotics course writes its models
     (Drake's own namespace on <robot>, point masses, an undeclared "world" parent link).
     Quirks: <material> elements without a name (colour only), the prismatic cart joint "x"
     has no <limit> at all, the pole joint "theta" is continuous; the pole hangs at theta = 0
     and is upright at theta = pi. Cart 10 kg, pole 1 kg point mass 0.5 m below its pivot.
     Written for pidpbc_pin's tests in this style; not a copy of any published file. -->
<robot xmlns="https://drake.mit.edu"
       xmlns:xsi="http://www.w3.org/2001/XMLSchema-instance"
       name="CartPole">
  <link name="ground">
    <visual>
      <origin xyz="0 0 -0.25"/>
      <geometry>
        <box size="10 1 0.5"/>
      </geometry>
      <material>
        <color rgba="0.93 0.74 0.4 1"/>
      </material>
    </visual>
  </link>

  <joint name="ground_is_world" type="fixed">
    <parent link="world"/>
    <child link="ground"/>
  </joint>

  <link name="cart">
    <inertial>
      <origin xyz="0 0 0.25"/>
      <mass value="10"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.25"/>
      <geometry>
        <box size="0.6 0.3 0.3"/>
      </geometry>
      <material>
        <color rgba="0.2 0.2 0.9 1"/>
      </material>
    </visual>
  </link>

  <link name="pole">
    <inertial>
      <origin xyz="0 0 -0.5"/>
      <mass value="1"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.25"/>
      <geometry>
        <cylinder length="0.5" radius="0.01"/>
      </geometry>
      <material>
        <color rgba="1 0 0 1"/>
      </material>
    </visual>
    <visual>
      <origin xyz="0 0 -0.5"/>
      <geometry>
        <sphere radius="0.05"/>
      </geometry>
      <material>
        <color rgba="0 0 1 1"/>
      </material>
    </visual>
  </link>

  <joint name="x" type="prismatic">
    <parent link="world"/>
    <child link="cart"/>
    <axis xyz="1 0 0"/>
  </joint>

  <joint name="theta" type="continuous">
    <parent link="cart"/>
    <child link="pole"/>
    <origin xyz="0 0 0.25"/>
    <axis xyz="0 -1 0"/>
  </joint>

  <transmission type="SimpleTransmission" name="cart_force">
    <actuator name="force"/>
    <joint name="x"/>
    <mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>

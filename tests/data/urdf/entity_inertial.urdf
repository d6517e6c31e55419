<?xml version="1.0"?>
<!-- A cart-pole whose inertial values and the cart's effort limit are XML entities declared
     in the DOCTYPE (as some generators write shared constants). Python's XML parser expands
     them; Pinocchio's reads no DTD and used to drop the <inertial> elements whose values are
     entities, so the checks and the dynamics saw two different robots. -->
<!DOCTYPE robot [
  <!ENTITY cart_mass "1.0">
  <!ENTITY pole_mass "0.1">
  <!ENTITY pole_ixx "1e-4">
  <!ENTITY cart_effort "20">
]>
<robot name="entity_cart_pole">
  <link name="world"/>
  <link name="cart_link">
    <inertial>
      <mass value="&cart_mass;"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <link name="pole_link">
    <inertial>
      <origin xyz="0 0 0.5" rpy="0 0 0"/>
      <mass value="&pole_mass;"/>
      <inertia ixx="&pole_ixx;" ixy="0" ixz="0" iyy="1e-4" iyz="0" izz="1e-6"/>
    </inertial>
  </link>
  <joint name="cart" type="prismatic">
    <parent link="world"/>
    <child link="cart_link"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="&cart_effort;" velocity="5"/>
  </joint>
  <joint name="pole" type="continuous">
    <parent link="cart_link"/>
    <child link="pole_link"/>
    <axis xyz="0 1 0"/>
  </joint>
  <transmission name="cart_transmission">
    <type>transmission_interface/SimpleTransmission</type>
    <joint name="cart"><hardwareInterface>EffortJointInterface</hardwareInterface></joint>
    <actuator name="cart_motor"><mechanicalReduction>1</mechanicalReduction></actuator>
  </transmission>
</robot>

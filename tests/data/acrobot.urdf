<?xml version="1.0"?>
<!-- Two-link arm with the parameters of M. W. Spong, "The swing up control problem for the
     Acrobot", IEEE Control Systems Magazine 15(1), 1995 (also those of Drake's
     examples/acrobot): m1 = m2 = 1 kg, l1 = 1 m, l2 = 2 m, lc1 = 0.5 m, lc2 = 1 m,
     I1 = 0.083 kg m^2, I2 = 0.33 kg m^2, g = 9.81 m/s^2. Links point up at q = 0 (the upright
     equilibrium). Acrobot: the elbow actuated. The pendubot uses this file with the
     shoulder actuated. -->
<robot name="acrobot">
  <link name="base"/>
  <link name="upper">
    <inertial><origin xyz="0 0 0.5"/><mass value="1.0"/>
      <inertia ixx="0.083" ixy="0" ixz="0" iyy="0.083" iyz="0" izz="0.001"/></inertial>
  </link>
  <joint name="shoulder" type="continuous">
    <parent link="base"/><child link="upper"/><axis xyz="0 1 0"/>
  </joint>
  <link name="lower">
    <inertial><origin xyz="0 0 1.0"/><mass value="1.0"/>
      <inertia ixx="0.33" ixy="0" ixz="0" iyy="0.33" iyz="0" izz="0.001"/></inertial>
  </link>
  <joint name="elbow" type="continuous">
    <parent link="upper"/><child link="lower"/><origin xyz="0 0 1.0"/><axis xyz="0 1 0"/>
  </joint>
</robot>

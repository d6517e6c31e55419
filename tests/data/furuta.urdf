<?xml version="1.0"?>
<robot name="furuta">
  <link name="base"/>
  <link name="arm">
    <inertial><origin xyz="0.1 0 0"/><mass value="0.1"/>
      <inertia ixx="1e-5" ixy="0" ixz="0" iyy="3.4e-4" iyz="0" izz="3.4e-4"/></inertial>
  </link>
  <joint name="arm" type="continuous">
    <parent link="base"/><child link="arm"/><origin xyz="0 0 0.3"/><axis xyz="0 0 1"/>
  </joint>
  <link name="pendulum">
    <inertial><origin xyz="0 0 0.15"/><mass value="0.05"/>
      <inertia ixx="3.8e-4" ixy="0" ixz="0" iyy="3.8e-4" iyz="0" izz="1e-6"/></inertial>
  </link>
  <joint name="pendulum" type="continuous">
    <parent link="arm"/><child link="pendulum"/><origin xyz="0.2 0 0"/><axis xyz="1 0 0"/>
  </joint>
</robot>

<?xml version="1.0"?>
<!-- A small test arm for tests/test_urdf.py: a continuous, a revolute and a prismatic joint on
     the chain base_link -> tool, a fixed flange (lumped into link3), a movable sensor branch off
     the chain (frozen and lumped into link2) and rotated joint origins. -->
<robot name="arm3">
  <link name="world"/>
  <joint name="world_joint" type="fixed">
    <parent link="world"/><child link="base_link"/>
    <origin xyz="0.1 -0.2 0.05" rpy="0 0 0.3"/>
  </joint>
  <link name="base_link">
    <inertial><origin xyz="0 0 0.05"/><mass value="2.0"/>
      <inertia ixx="0.01" ixy="0" ixz="0" iyy="0.01" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name="j1" type="continuous">
    <parent link="base_link"/><child link="link1"/>
    <origin xyz="0 0 0.1" rpy="0 0 0"/><axis xyz="0 0 1"/>
    <limit effort="40" velocity="3"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0.01 0.02 0.15" rpy="0.1 0.2 0.3"/><mass value="1.5"/>
      <inertia ixx="0.02" ixy="0.001" ixz="0" iyy="0.025" iyz="0.002" izz="0.01"/></inertial>
  </link>
  <joint name="j2" type="revolute">
    <parent link="link1"/><child link="link2"/>
    <origin xyz="0 0.05 0.3" rpy="0.2 -0.1 0.4"/><axis xyz="0 0.6 0.8"/>
    <limit lower="-1.5" upper="2.0" effort="30" velocity="2"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0.2 0 0.01"/><mass value="1.0"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.02" iyz="0" izz="0.02"/></inertial>
  </link>
  <joint name="sensor_joint" type="revolute">
    <parent link="link2"/><child link="sensor"/>
    <origin xyz="0.1 0.05 0" rpy="0 0 0"/><axis xyz="1 0 0"/>
    <limit lower="-1" upper="1" effort="1" velocity="1"/>
  </joint>
  <link name="sensor">
    <inertial><origin xyz="0 0.02 0"/><mass value="0.3"/>
      <inertia ixx="0.0003" ixy="0" ixz="0" iyy="0.0003" iyz="0" izz="0.0003"/></inertial>
  </link>
  <joint name="j3" type="prismatic">
    <parent link="link2"/><child link="link3"/>
    <origin xyz="0.4 0 0" rpy="0 0.3 0"/><axis xyz="1 0 0"/>
    <limit lower="0.0" upper="0.25" effort="200" velocity="0.5"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0.05 0 0"/><mass value="0.5"/>
      <inertia ixx="0.0005" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.002"/></inertial>
  </link>
  <joint name="flange_joint" type="fixed">
    <parent link="link3"/><child link="tool"/>
    <origin xyz="0.1 0 0.02" rpy="0 1.5707963267948966 0"/>
  </joint>
  <link name="tool">
    <inertial><origin xyz="0 0 0.03"/><mass value="0.2"/>
      <inertia ixx="0.0001" ixy="0" ixz="0" iyy="0.0001" iyz="0" izz="0.0001"/></inertial>
  </link>
</robot>

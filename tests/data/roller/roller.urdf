<?xml version="1.0"?>
<!-- An 11-kg two-wheeled robot unlike ALTER-EGO, for the tests: one 3-joint arm (shoulder pitch, shoulder roll about x, elbow), 0.08-m wheels, 6-N·m wheel motors, joint friction on the wheels. -->
<robot name="roller">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.25"/><mass value="8.0"/><inertia ixx="0.2" iyy="0.2" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.25"/><geometry><box size="0.15 0.3 0.4"/></geometry></collision>
  </link>
  <link name="head"><inertial><mass value="0.5"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="head_fixed" type="fixed"><parent link="base_link"/><child link="head"/><origin xyz="0 0 0.5"/></joint>
  <link name="wheel_r"><inertial><mass value="0.6"/><inertia ixx="0.002" iyy="0.004" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.08" length="0.03"/></geometry></collision></link>
  <link name="wheel_l"><inertial><mass value="0.6"/><inertia ixx="0.002" iyy="0.004" izz="0.002" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.08" length="0.03"/></geometry></collision></link>
  <joint name="wr" type="continuous"><parent link="base_link"/><child link="wheel_r"/><origin xyz="0 -0.18 0"/><axis xyz="0 1 0"/><limit effort="6" velocity="40"/><dynamics damping="0.05" friction="0.02"/></joint>
  <joint name="wl" type="continuous"><parent link="base_link"/><child link="wheel_l"/><origin xyz="0 0.18 0"/><axis xyz="0 1 0"/><limit effort="6" velocity="40"/><dynamics damping="0.05" friction="0.02"/></joint>
  <link name="upper"><inertial><origin xyz="0 0 -0.1"/><mass value="0.7"/><inertia ixx="0.003" iyy="0.003" izz="0.0005" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="shoulder_roll_link"><inertial><mass value="0.2"/><inertia ixx="0.0002" iyy="0.0002" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fore"><inertial><origin xyz="0 0 -0.1"/><mass value="0.4"/><inertia ixx="0.0015" iyy="0.0015" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="tool"/>
  <joint name="sp" type="revolute"><parent link="base_link"/><child link="shoulder_roll_link"/><origin xyz="0 -0.2 0.4"/><axis xyz="0 1 0"/><limit lower="-3" upper="3" effort="5" velocity="6"/></joint>
  <joint name="sr" type="revolute"><parent link="shoulder_roll_link"/><child link="upper"/><origin xyz="0 0 0"/><axis xyz="1 0 0"/><limit lower="-1.5" upper="0.3" effort="4" velocity="6"/></joint>
  <joint name="el" type="revolute"><parent link="upper"/><child link="fore"/><origin xyz="0 0 -0.2"/><axis xyz="0 1 0"/><limit lower="-2.5" upper="0" effort="2" velocity="8"/></joint>
  <joint name="tool_j" type="fixed"><parent link="fore"/><child link="tool"/><origin xyz="0 0 -0.2"/></joint>
</robot>

<?xml version="1.0"?>
<!-- wheels on an intermediate link "chassis" (fixed to base_link), wheel joint frames rotated by rpy, axis along z; sphere wheels; a prismatic lift (actuated in lift.toml); 2-joint arms on the lifted torso -->
<robot name="inter">
  <link name="base_link">
    <inertial><origin xyz="0 0 0.1"/><mass value="4.0"/><inertia ixx="0.05" iyy="0.05" izz="0.03" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>
  <link name="chassis"><inertial><mass value="1.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="chassis_fixed" type="fixed"><parent link="base_link"/><child link="chassis"/><origin xyz="0 0 -0.05"/></joint>
  <link name="wheel_r"><inertial><mass value="0.7"/><inertia ixx="0.003" iyy="0.003" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="0.12"/></geometry></collision></link>
  <link name="wheel_l"><inertial><mass value="0.7"/><inertia ixx="0.003" iyy="0.003" izz="0.005" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><geometry><sphere radius="0.12"/></geometry></collision></link>
  <joint name="wr" type="continuous"><parent link="chassis"/><child link="wheel_r"/><origin xyz="0 -0.22 0" rpy="1.5708 0 0"/><axis xyz="0 0 -1"/><limit effort="12" velocity="40"/></joint>
  <joint name="wl" type="continuous"><parent link="chassis"/><child link="wheel_l"/><origin xyz="0 0.22 0" rpy="-1.5708 0 0"/><axis xyz="0 0 1"/><limit effort="12" velocity="40"/></joint>
  <link name="torso"><inertial><origin xyz="0 0 0.2"/><mass value="7.0"/><inertia ixx="0.2" iyy="0.2" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.2"/><geometry><box size="0.2 0.3 0.4"/></geometry></collision></link>
  <joint name="lift" type="prismatic"><parent link="base_link"/><child link="torso"/><origin xyz="0 0 0.15"/><axis xyz="0 0 1"/><limit lower="0" upper="0.2" effort="200" velocity="0.2"/></joint>
  <link name="ua_r"><inertial><origin xyz="0 0 -0.1"/><mass value="0.6"/><inertia ixx="0.002" iyy="0.002" izz="0.0003" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fa_r"><inertial><origin xyz="0 0 -0.1"/><mass value="0.4"/><inertia ixx="0.0015" iyy="0.0015" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="ua_l"><inertial><origin xyz="0 0 -0.1"/><mass value="0.6"/><inertia ixx="0.002" iyy="0.002" izz="0.0003" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fa_l"><inertial><origin xyz="0 0 -0.1"/><mass value="0.4"/><inertia ixx="0.0015" iyy="0.0015" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="sh_r" type="revolute"><parent link="torso"/><child link="ua_r"/><origin xyz="0 -0.2 0.35"/><axis xyz="0 -1 0"/><limit lower="-1" upper="3" effort="6" velocity="6"/></joint>
  <joint name="el_r" type="revolute"><parent link="ua_r"/><child link="fa_r"/><origin xyz="0 0 -0.2"/><axis xyz="0 -1 0"/><limit lower="-0.2" upper="2.4" effort="3" velocity="8"/></joint>
  <joint name="sh_l" type="revolute"><parent link="torso"/><child link="ua_l"/><origin xyz="0 0.2 0.35"/><axis xyz="0 -1 0"/><limit lower="-1" upper="3" effort="6" velocity="6"/></joint>
  <joint name="el_l" type="revolute"><parent link="ua_l"/><child link="fa_l"/><origin xyz="0 0 -0.2"/><axis xyz="0 -1 0"/><limit lower="-0.2" upper="2.4" effort="3" velocity="8"/></joint>
  <link name="hand_r"/><link name="hand_l"/>
  <joint name="hr" type="fixed"><parent link="fa_r"/><child link="hand_r"/><origin xyz="0 0 -0.2"/></joint>
  <joint name="hl" type="fixed"><parent link="fa_l"/><child link="hand_l"/><origin xyz="0 0 -0.2"/></joint>
</robot>

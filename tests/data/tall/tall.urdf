<?xml version="1.0"?>
<!-- A test robot unlike ALTER-EGO: 40 kg, about 1.4 m tall, 4-joint arms (meshes removed). -->
<robot name="tall">
  <link name="base_link"><inertial><origin xyz="0 0 0.05"/><mass value="6.0"/><inertia ixx="0.05" iyy="0.05" izz="0.05" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 0.05"/><geometry><box size="0.2 0.4 0.1"/></geometry></collision></link>
  <link name="torso"><inertial><origin xyz="0 0 0.5"/><mass value="22.0"/><inertia ixx="2.0" iyy="2.0" izz="0.4" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="torso_fixed" type="fixed"><parent link="base_link"/><child link="torso"/><origin xyz="0 0 0.15"/></joint>
  <link name="head"><inertial><mass value="2.0"/><inertia ixx="0.01" iyy="0.01" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <joint name="neck" type="revolute"><parent link="torso"/><child link="head"/><origin xyz="0 0 1.1"/><axis xyz="0 0 1"/><limit lower="-1" upper="1" effort="5" velocity="2"/></joint>
  <link name="wheel_r"><inertial><mass value="1.5"/><inertia ixx="0.01" iyy="0.017" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.15" length="0.05"/></geometry></collision></link>
  <link name="wheel_l"><inertial><mass value="1.5"/><inertia ixx="0.01" iyy="0.017" izz="0.01" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin rpy="1.5708 0 0"/><geometry><cylinder radius="0.15" length="0.05"/></geometry></collision></link>
  <joint name="wr" type="continuous"><parent link="base_link"/><child link="wheel_r"/><origin xyz="0 -0.25 0"/><axis xyz="0 1 0"/><limit effort="40" velocity="30"/></joint>
  <joint name="wl" type="continuous"><parent link="base_link"/><child link="wheel_l"/><origin xyz="0 0.25 0"/><axis xyz="0 1 0"/><limit effort="40" velocity="30"/></joint>

  <link name="sp_r_link"><inertial><mass value="0.4"/><inertia ixx="0.0004" iyy="0.0004" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="sr_r_link"><inertial><mass value="0.4"/><inertia ixx="0.0004" iyy="0.0004" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="ua_r"><inertial><origin xyz="0 0 -0.15"/><mass value="1.5"/><inertia ixx="0.012" iyy="0.012" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fa_r"><inertial><origin xyz="0 0 -0.13"/><mass value="1.0"/><inertia ixx="0.006" iyy="0.006" izz="0.0006" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="hand_r"/>
  <joint name="sp_r" type="revolute"><parent link="torso"/><child link="sp_r_link"/><origin xyz="0 -0.28 0.95"/><axis xyz="0 -1 0"/><limit lower="-1" upper="3" effort="25" velocity="5"/></joint>
  <joint name="sr_r" type="revolute"><parent link="sp_r_link"/><child link="sr_r_link"/><axis xyz="1 0 0"/><limit lower="-0.2" upper="1.5" effort="20" velocity="5"/></joint>
  <joint name="sy_r" type="revolute"><parent link="sr_r_link"/><child link="ua_r"/><axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="10" velocity="6"/></joint>
  <joint name="el_r" type="revolute"><parent link="ua_r"/><child link="fa_r"/><origin xyz="0 0 -0.3"/><axis xyz="0 -1 0"/><limit lower="-0.2" upper="2.4" effort="12" velocity="6"/></joint>
  <joint name="hand_r_j" type="fixed"><parent link="fa_r"/><child link="hand_r"/><origin xyz="0 0 -0.28"/></joint>
  <link name="sp_l_link"><inertial><mass value="0.4"/><inertia ixx="0.0004" iyy="0.0004" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="sr_l_link"><inertial><mass value="0.4"/><inertia ixx="0.0004" iyy="0.0004" izz="0.0004" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="ua_l"><inertial><origin xyz="0 0 -0.15"/><mass value="1.5"/><inertia ixx="0.012" iyy="0.012" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="fa_l"><inertial><origin xyz="0 0 -0.13"/><mass value="1.0"/><inertia ixx="0.006" iyy="0.006" izz="0.0006" ixy="0" ixz="0" iyz="0"/></inertial></link>
  <link name="hand_l"/>
  <joint name="sp_l" type="revolute"><parent link="torso"/><child link="sp_l_link"/><origin xyz="0 0.28 0.95"/><axis xyz="0 -1 0"/><limit lower="-1" upper="3" effort="25" velocity="5"/></joint>
  <joint name="sr_l" type="revolute"><parent link="sp_l_link"/><child link="sr_l_link"/><axis xyz="-1 0 0"/><limit lower="-0.2" upper="1.5" effort="20" velocity="5"/></joint>
  <joint name="sy_l" type="revolute"><parent link="sr_l_link"/><child link="ua_l"/><axis xyz="0 0 1"/><limit lower="-1.5" upper="1.5" effort="10" velocity="6"/></joint>
  <joint name="el_l" type="revolute"><parent link="ua_l"/><child link="fa_l"/><origin xyz="0 0 -0.3"/><axis xyz="0 -1 0"/><limit lower="-0.2" upper="2.4" effort="12" velocity="6"/></joint>
  <joint name="hand_l_j" type="fixed"><parent link="fa_l"/><child link="hand_l"/><origin xyz="0 0 -0.28"/></joint>
</robot>

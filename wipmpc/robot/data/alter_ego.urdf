<?xml version="1.0"?>
<!--
  ALTER-EGO, reduced to the degrees of freedom of the paper (Sect. V): two wheels, and per arm a
  shoulder pitch and an elbow. Written for wipmpc; every number carries its source:
    [P]   the paper (../shared/seed/000_c1c936b741567794.txt), Sect. V: total mass 21.32 kg,
          upper arm 1.8 kg, forearm 1.0 kg, R = 0.13 m, a = 0.248 m, torque limits 10 / 6 / 1.1 N·m.
    [EGO] the public EGO / ALTER-EGO robot descriptions: shoulder joint origins (0.022, ±0.189,
          0.658) m from the wheel-axle centre, upper arm 0.168 m, forearm 0.180 m, wheel mass
          1.2175 kg and inertia diag(4.977e-3, 4.977e-3, 8.859e-3) kg·m² (spin axis z),
          body centre of mass 0.25-0.33 m above the axle.
    [W]   chosen by wipmpc where neither source gives the number (plausible values, see the comment).
  Mass budget [P]: 21.32 = torso 12.485 [W] + head 0.8 [W] + 2 x wheel 1.2175 [EGO]
                           + 2 x (upper arm 1.8 + forearm 1.0) [P].
  Conventions: torso frame at the wheel-axle centre, x forward, y to the left, z up; at zero the
  arms hang straight down; positive shoulder pitch raises the arm forward, positive elbow flexes
  the forearm forward (axes -y).
-->
<robot name="alter_ego">
  <!-- The body that pitches. The loader adds the planar base motion and the pitch as the root joint. -->
  <link name="torso">
    <inertial>
      <!-- CoM 0.28 m above the axle [EGO: 0.25-0.33 m]; x offset 0 [W]. -->
      <origin xyz="0.0 0.0 0.28" rpy="0 0 0"/>
      <!-- mass [P budget]; inertia of a 0.25 x 0.40 x 0.75 m box of that mass [W] -->
      <mass value="12.485"/>
      <inertia ixx="0.7517" iyy="0.6503" izz="0.2315" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.35" rpy="0 0 0"/>
      <geometry><box size="0.20 0.34 0.60"/></geometry>
    </visual>
  </link>

  <!-- A neck joint that the paper does not use: the joint map locks it (Pinocchio reduced model). -->
  <joint name="neck_yaw_joint" type="revolute">
    <origin xyz="0.0 0.0 0.76" rpy="0 0 0"/>  <!-- [W] above the shoulders (0.658 [EGO]) -->
    <parent link="torso"/>
    <child link="head"/>
    <axis xyz="0 0 1"/>
    <limit lower="-1.5" upper="1.5" effort="2.0" velocity="3.0"/>  <!-- [W] -->
  </joint>
  <link name="head">
    <inertial>
      <origin xyz="0.0 0.0 0.08" rpy="0 0 0"/>  <!-- [W] -->
      <mass value="0.8"/>  <!-- [W] -->
      <inertia ixx="0.0021" iyy="0.0021" izz="0.0021" ixy="0" ixz="0" iyz="0"/>  <!-- 0.8 kg sphere r=0.08 [W] -->
    </inertial>
  </link>

  <!-- Wheels: continuous joints; origins at ±a = ±0.248 m [P] on the axle; the link frame is
       turned so that its z axis (the spin axis of the [EGO] inertia) is the torso's +y. -->
  <joint name="right_wheel_joint" type="continuous">
    <origin xyz="0.0 -0.248 0.0" rpy="-1.5707963267948966 0 0"/>
    <parent link="torso"/>
    <child link="right_wheel"/>
    <axis xyz="0 0 1"/>
    <limit effort="10.0" velocity="30.0"/>  <!-- effort [P]; velocity 30 rad/s = 3.9 m/s [W] -->
  </joint>
  <link name="right_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.2175"/>  <!-- [EGO] -->
      <inertia ixx="4.977e-3" iyy="4.977e-3" izz="8.859e-3" ixy="0" ixz="0" iyz="0"/>  <!-- [EGO] -->
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.13" length="0.05"/></geometry>  <!-- R [P]; width [W] -->
    </collision>
  </link>
  <joint name="left_wheel_joint" type="continuous">
    <origin xyz="0.0 0.248 0.0" rpy="-1.5707963267948966 0 0"/>
    <parent link="torso"/>
    <child link="left_wheel"/>
    <axis xyz="0 0 1"/>
    <limit effort="10.0" velocity="30.0"/>
  </joint>
  <link name="left_wheel">
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="1.2175"/>
      <inertia ixx="4.977e-3" iyy="4.977e-3" izz="8.859e-3" ixy="0" ixz="0" iyz="0"/>
    </inertial>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.13" length="0.05"/></geometry>
    </collision>
  </link>

  <!-- Right arm: shoulder pitch at (0.022, -0.189, 0.658) [EGO], upper arm 0.168 m [EGO] of 1.8 kg
       [P], forearm 0.180 m [EGO] of 1.0 kg [P]. Upper arm: CoM at mid-length, slender-rod inertia
       (m L^2 / 12, radius 0.03 m about the long axis) [W]. Forearm: the 1.0 kg [P] includes the hand
       at the wrist, so its CoM is beyond mid-length: 0.75 kg of tube at 0.09 m plus a 0.25 kg hand
       at 0.15 m puts it at 0.105 m, and its inertia about the CoM is 3.0e-3 kg·m² [W]. Held
       horizontal, the forearm then loads the elbow with 1.03 N·m, 94 % of its 1.1 N·m limit, in line
       with the paper's Fig. 7, where the elbow reaches its limit. Position limits [W]; efforts [P]. -->
  <joint name="right_shoulder_pitch_joint" type="revolute">
    <origin xyz="0.022 -0.189 0.658" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="right_upper_arm"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.0" upper="3.0" effort="6.0" velocity="6.0"/>
  </joint>
  <link name="right_upper_arm">
    <inertial>
      <origin xyz="0 0 -0.084" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="4.234e-3" iyy="4.234e-3" izz="8.1e-4" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="right_elbow_joint" type="revolute">
    <origin xyz="0 0 -0.168" rpy="0 0 0"/>
    <parent link="right_upper_arm"/>
    <child link="right_forearm"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.2" upper="2.4" effort="1.1" velocity="8.0"/>
  </joint>
  <link name="right_forearm">
    <inertial>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="3.0e-3" iyy="3.0e-3" izz="5.5e-4" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="right_hand_joint" type="fixed">
    <origin xyz="0 0 -0.180" rpy="0 0 0"/>  <!-- end of the 0.180 m forearm [EGO] -->
    <parent link="right_forearm"/>
    <child link="right_hand"/>
  </joint>
  <link name="right_hand"/>

  <!-- Left arm: mirror image of the right one. -->
  <joint name="left_shoulder_pitch_joint" type="revolute">
    <origin xyz="0.022 0.189 0.658" rpy="0 0 0"/>
    <parent link="torso"/>
    <child link="left_upper_arm"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-1.0" upper="3.0" effort="6.0" velocity="6.0"/>
  </joint>
  <link name="left_upper_arm">
    <inertial>
      <origin xyz="0 0 -0.084" rpy="0 0 0"/>
      <mass value="1.8"/>
      <inertia ixx="4.234e-3" iyy="4.234e-3" izz="8.1e-4" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="left_elbow_joint" type="revolute">
    <origin xyz="0 0 -0.168" rpy="0 0 0"/>
    <parent link="left_upper_arm"/>
    <child link="left_forearm"/>
    <axis xyz="0 -1 0"/>
    <limit lower="-0.2" upper="2.4" effort="1.1" velocity="8.0"/>
  </joint>
  <link name="left_forearm">
    <inertial>
      <origin xyz="0 0 -0.105" rpy="0 0 0"/>
      <mass value="1.0"/>
      <inertia ixx="3.0e-3" iyy="3.0e-3" izz="5.5e-4" ixy="0" ixz="0" iyz="0"/>
    </inertial>
  </link>
  <joint name="left_hand_joint" type="fixed">
    <origin xyz="0 0 -0.180" rpy="0 0 0"/>
    <parent link="left_forearm"/>
    <child link="left_hand"/>
  </joint>
  <link name="left_hand"/>
</robot>

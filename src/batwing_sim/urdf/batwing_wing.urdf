<?xml version="1.0"?>
<!-- The twin's wing (seed paper, Fig. 1 and Table I) for robot_state_publisher and RViz.
     Joint names match /batwing/sim/joint_states (batwing_sim.model.JOINT_NAMES).
     Frames as in batwing_sim/MODEL.md: batwing_base has x along the flapping axis (toward the
     leading edge), y along the outstretched wing, z up; every link lies along its local y.
     q1 (shoulder) rotates about base x; q2 (arm), q3 (elbow), q4 (wrist) about the local z.
     Masses, lengths and inertias: Table I (config/table1.yaml); COM at each link's midpoint.
     The passive joints are coupled by eq. 1 (q3 = 2 q2, q4 = 2 q3 - 20 deg) in the model. -->
<robot name="batwing_wing">
  <material name="bone"><color rgba="0.85 0.8 0.7 1.0"/></material>
  <material name="membrane"><color rgba="0.3 0.3 0.35 0.6"/></material>

  <link name="batwing_base"/>

  <!-- between q1 and q2: the wing frame w = R_x(q1) base -->
  <link name="wing_frame">
    <inertial>
      <origin xyz="0 0 0"/>
      <mass value="1e-6"/>
      <inertia ixx="1e-12" ixy="0" ixz="0" iyy="1e-12" iyz="0" izz="1e-12"/>
    </inertial>
  </link>

  <joint name="shoulder" type="revolute">
    <parent link="batwing_base"/>
    <child link="wing_frame"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="-1.5708" upper="1.5708" effort="1.0" velocity="60.0"/>
  </joint>

  <link name="arm">
    <visual>
      <origin xyz="0 0.017 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.003" length="0.034"/></geometry>
      <material name="bone"/>
    </visual>
    <inertial>
      <origin xyz="0 0.017 0"/>
      <mass value="0.011"/>
      <inertia ixx="3.3e-05" ixy="0" ixz="0" iyy="1.7e-07" iyz="0" izz="3.3e-05"/>
    </inertial>
  </link>

  <joint name="arm" type="revolute">
    <parent link="wing_frame"/>
    <child link="arm"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="1.0" velocity="100.0"/>
  </joint>

  <link name="forearm">
    <visual>
      <origin xyz="0 0.031 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.0025" length="0.062"/></geometry>
      <material name="bone"/>
    </visual>
    <inertial>
      <origin xyz="0 0.031 0"/>
      <mass value="0.0198"/>
      <inertia ixx="6.2e-05" ixy="0" ixz="0" iyy="7.6e-07" iyz="0" izz="6.3e-05"/>
    </inertial>
  </link>

  <joint name="elbow" type="revolute">
    <parent link="arm"/>
    <child link="forearm"/>
    <origin xyz="0 0.034 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.1416" upper="3.1416" effort="1.0" velocity="200.0"/>
  </joint>

  <link name="hand">
    <visual>
      <origin xyz="0 0.047 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.002" length="0.094"/></geometry>
      <material name="bone"/>
    </visual>
    <inertial>
      <origin xyz="0 0.047 0"/>
      <mass value="0.021"/>
      <inertia ixx="1.0e-05" ixy="0" ixz="0" iyy="7.9e-07" iyz="0" izz="1.1e-05"/>
    </inertial>
  </link>

  <joint name="wrist" type="revolute">
    <parent link="forearm"/>
    <child link="hand"/>
    <origin xyz="0 0.062 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.2832" upper="6.2832" effort="1.0" velocity="400.0"/>
  </joint>

  <link name="hand_tip"/>

  <joint name="hand_tip" type="fixed">
    <parent link="hand"/>
    <child link="hand_tip"/>
    <origin xyz="0 0.094 0" rpy="0 0 0"/>
  </joint>
</robot>

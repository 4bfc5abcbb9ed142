<?xml version="1.0"?>
<!-- A low-poly 6-DoF arm with the proportions of the Agilex (Piper-class) arm and a 1-DoF parallel gripper
     whose two fingertips carry soft gel pads. Primitives only: TinyRenderer's cost grows with triangles.
     Zero pose points the arm straight up. Gel pad frame convention (vitacbullet.tactile): origin at the centre
     of the gel's outer surface, +z the outward normal, image columns along +x, rows along +y.
     The pads have no visual shape, so the gel camera inside each pad never sees its own gel. -->
<robot name="vitac_arm">
  <material name="grey"><color rgba="0.55 0.57 0.6 1"/></material>
  <material name="dark"><color rgba="0.15 0.15 0.17 1"/></material>
  <material name="white"><color rgba="0.9 0.9 0.92 1"/></material>

  <link name="base_link">
    <inertial><origin xyz="0 0 0.03"/><mass value="2.0"/><inertia ixx="0.003" iyy="0.003" izz="0.003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.03"/><geometry><box size="0.1 0.1 0.06"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.03"/><geometry><box size="0.1 0.1 0.06"/></geometry></collision>
  </link>

  <joint name="joint1" type="revolute">
    <parent link="base_link"/><child link="link1"/><origin xyz="0 0 0.06"/><axis xyz="0 0 1"/>
    <limit lower="-2.6" upper="2.6" effort="60" velocity="3.0"/><dynamics damping="0.5"/>
  </joint>
  <link name="link1">
    <inertial><origin xyz="0 0 0.03"/><mass value="1.0"/><inertia ixx="0.001" iyy="0.001" izz="0.001" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.0315"/><geometry><box size="0.08 0.08 0.063"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.0315"/><geometry><box size="0.08 0.08 0.063"/></geometry></collision>
  </link>

  <joint name="joint2" type="revolute">
    <parent link="link1"/><child link="link2"/><origin xyz="0 0 0.063"/><axis xyz="0 1 0"/>
    <limit lower="-2.0" upper="2.0" effort="60" velocity="3.0"/><dynamics damping="0.5"/>
  </joint>
  <link name="link2">
    <inertial><origin xyz="0 0 0.14"/><mass value="1.0"/><inertia ixx="0.007" iyy="0.007" izz="0.0005" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.1425"/><geometry><box size="0.05 0.05 0.285"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.1425"/><geometry><box size="0.05 0.05 0.285"/></geometry></collision>
  </link>

  <joint name="joint3" type="revolute">
    <parent link="link2"/><child link="link3"/><origin xyz="0 0 0.285"/><axis xyz="0 1 0"/>
    <limit lower="-2.7" upper="2.7" effort="40" velocity="3.0"/><dynamics damping="0.4"/>
  </joint>
  <link name="link3">
    <inertial><origin xyz="0 0 0.125"/><mass value="0.7"/><inertia ixx="0.004" iyy="0.004" izz="0.0003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.125"/><geometry><box size="0.045 0.045 0.25"/></geometry><material name="white"/></visual>
    <collision><origin xyz="0 0 0.125"/><geometry><box size="0.045 0.045 0.25"/></geometry></collision>
  </link>

  <joint name="joint4" type="revolute">
    <parent link="link3"/><child link="link4"/><origin xyz="0 0 0.25"/><axis xyz="0 0 1"/>
    <limit lower="-2.9" upper="2.9" effort="15" velocity="4.0"/><dynamics damping="0.2"/>
  </joint>
  <link name="link4">
    <inertial><origin xyz="0 0 0.025"/><mass value="0.3"/><inertia ixx="0.0002" iyy="0.0002" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.025"/><geometry><box size="0.045 0.045 0.05"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.025"/><geometry><box size="0.045 0.045 0.05"/></geometry></collision>
  </link>

  <joint name="joint5" type="revolute">
    <parent link="link4"/><child link="link5"/><origin xyz="0 0 0.05"/><axis xyz="0 1 0"/>
    <limit lower="-2.1" upper="2.1" effort="15" velocity="4.0"/><dynamics damping="0.2"/>
  </joint>
  <link name="link5">
    <inertial><origin xyz="0 0 0.02"/><mass value="0.3"/><inertia ixx="0.0002" iyy="0.0002" izz="0.0002" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.02"/><geometry><box size="0.04 0.04 0.04"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0 0.02"/><geometry><box size="0.04 0.04 0.04"/></geometry></collision>
  </link>

  <joint name="joint6" type="revolute">
    <parent link="link5"/><child link="link6"/><origin xyz="0 0 0.04"/><axis xyz="0 0 1"/>
    <limit lower="-3.0" upper="3.0" effort="10" velocity="5.0"/><dynamics damping="0.1"/>
  </joint>
  <!-- flange + palm of the gripper -->
  <link name="link6">
    <inertial><origin xyz="0 0 0.025"/><mass value="0.4"/><inertia ixx="0.0003" iyy="0.0003" izz="0.0003" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0 0.025"/><geometry><box size="0.05 0.11 0.05"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.025"/><geometry><box size="0.05 0.11 0.05"/></geometry></collision>
  </link>

  <!-- fingers: the pad's outer surface sits at the finger frame's y = 0, so the opening equals
       q_left + q_right. The finger body lies behind the 4 mm gel. -->
  <joint name="finger_left_joint" type="prismatic">
    <parent link="link6"/><child link="finger_left"/><origin xyz="0 0 0.05"/><axis xyz="0 1 0"/>
    <limit lower="0.0" upper="0.04" effort="40" velocity="0.2"/><dynamics damping="1.0"/>
  </joint>
  <link name="finger_left">
    <inertial><origin xyz="0 0.008 0.03"/><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 0.0085 0.0275"/><geometry><box size="0.024 0.009 0.055"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 0.0085 0.0275"/><geometry><box size="0.024 0.009 0.055"/></geometry></collision>
  </link>
  <joint name="pad_left_joint" type="fixed">
    <parent link="finger_left"/><child link="pad_left"/><origin xyz="0 0 0.045" rpy="1.5707963 0 0"/>
  </joint>
  <link name="pad_left">
    <inertial><origin xyz="0 0 -0.002"/><mass value="0.005"/><inertia ixx="1e-7" iyy="1e-7" izz="1e-7" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.002"/><geometry><box size="0.020 0.015 0.004"/></geometry></collision>
  </link>

  <joint name="finger_right_joint" type="prismatic">
    <parent link="link6"/><child link="finger_right"/><origin xyz="0 0 0.05"/><axis xyz="0 -1 0"/>
    <limit lower="0.0" upper="0.04" effort="40" velocity="0.2"/><dynamics damping="1.0"/>
  </joint>
  <link name="finger_right">
    <inertial><origin xyz="0 -0.008 0.03"/><mass value="0.05"/><inertia ixx="1e-5" iyy="1e-5" izz="1e-5" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="0 -0.0085 0.0275"/><geometry><box size="0.024 0.009 0.055"/></geometry><material name="grey"/></visual>
    <collision><origin xyz="0 -0.0085 0.0275"/><geometry><box size="0.024 0.009 0.055"/></geometry></collision>
  </link>
  <joint name="pad_right_joint" type="fixed">
    <parent link="finger_right"/><child link="pad_right"/><origin xyz="0 0 0.045" rpy="1.5707963 0 3.1415927"/>
  </joint>
  <link name="pad_right">
    <inertial><origin xyz="0 0 -0.002"/><mass value="0.005"/><inertia ixx="1e-7" iyy="1e-7" izz="1e-7" ixy="0" ixz="0" iyz="0"/></inertial>
    <collision><origin xyz="0 0 -0.002"/><geometry><box size="0.020 0.015 0.004"/></geometry></collision>
  </link>

  <!-- tool centre point: between the pad centres; IK target for the experts -->
  <joint name="tcp_joint" type="fixed">
    <parent link="link6"/><child link="tcp"/><origin xyz="0 0 0.095"/>
  </joint>
  <link name="tcp">
    <inertial><mass value="0.001"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>
  </link>

  <!-- wrist camera: on the palm, looking along the tool axis past the fingers -->
  <joint name="wrist_camera_joint" type="fixed">
    <parent link="link6"/><child link="wrist_camera"/><origin xyz="0.045 0 0.03"/>
  </joint>
  <link name="wrist_camera">
    <inertial><mass value="0.001"/><inertia ixx="1e-9" iyy="1e-9" izz="1e-9" ixy="0" ixz="0" iyz="0"/></inertial>
    <visual><origin xyz="-0.01 0 0"/><geometry><box size="0.02 0.03 0.02"/></geometry><material name="dark"/></visual>
  </link>
</robot>

<?xml version="1.0"?>
<!--
  Barrett-style three-finger hand for loadshare_ros (BH8-282 proportions, simplified geometry).

  Frames (bh_base_link is bolted to the arm's flange, z out of the flange):
    grasp_frame  the TCP at the centre of the palm surface (z = 0.08 m from the flange).
                 Axes follow the grasp convention of docs/interface.md: z = approach direction (out of
                 the palm, into the object), y = the fingers' closing direction (finger 3 sits at
                 -y, fingers 1 and 2 at +y), x = y cross z.
  Joints (4 actuated, as the BH8-282's four motors; 4 mimic):
    bh_j11_joint  spread of finger 1 about the palm normal, 0..pi; bh_j21_joint mimics it (finger 2
                  turns the other way, so the pair opens symmetrically).
    bh_jX2_joint  proximal flexion of finger X, 0 (straight, fully open) .. 140 deg (closed).
    bh_jX3_joint  distal flexion, coupled to the proximal joint by 1/3 (the TorqueSwitch coupling
                  while the finger moves freely).
  Opening: with the fingers straight the inner faces of opposing fingers are 2 * 0.19 - 0.02 =
  0.36 m apart along y: the largest width the hand can enclose, equal to the pre-planner's
  gripper.max_opening (core/grasps.py). Fingers 1 and 2 are 0.05 m apart centre to centre
  (gripper.finger_spread), 0.025 m wide (gripper.finger_width), 0.02 m thick
  (gripper.finger_thickness); finger links 0.07 m (proximal) and 0.056 m (distal) long as on the
  BH8-282. The knuckles sit on a bar wider than the real palm so that the finger span matches
  the opening the pre-planner plans with; the wrist and palm are 0.08 m deep (gripper.palm_depth).
  Collision geometry: boxes and cylinders only (cheap coal checks).
-->
<robot name="barrett_hand">
  <material name="grey"><color rgba="0.6 0.6 0.6 1"/></material>
  <material name="dark"><color rgba="0.2 0.2 0.2 1"/></material>

  <link name="bh_base_link">
    <inertial>
      <origin xyz="0 0 0.045"/>
      <mass value="0.98"/>
      <inertia ixx="0.002" ixy="0" ixz="0" iyy="0.002" iyz="0" izz="0.001"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0.03"/>
      <geometry><cylinder radius="0.045" length="0.06"/></geometry>
      <material name="grey"/>
    </visual>
    <visual>
      <origin xyz="0 0 0.07"/>
      <geometry><box size="0.09 0.405 0.02"/></geometry>
      <material name="grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.03"/>
      <geometry><cylinder radius="0.045" length="0.06"/></geometry>
    </collision>
    <collision>
      <origin xyz="0 0 0.07"/>
      <geometry><box size="0.09 0.405 0.02"/></geometry>
    </collision>
  </link>

  <link name="grasp_frame"/>
  <joint name="bh_grasp_frame_joint" type="fixed">
    <parent link="bh_base_link"/>
    <child link="grasp_frame"/>
    <origin xyz="0 0 0.08" rpy="0 0 0"/>
  </joint>

  <!-- Finger 1 (+x, +y) and finger 2 (-x, +y): spread knuckle, then proximal and distal links. -->
  <link name="bh_finger_11_link">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.0125" length="0.01"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="bh_j11_joint" type="revolute">
    <parent link="bh_base_link"/>
    <child link="bh_finger_11_link"/>
    <origin xyz="0.025 0.19 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="0" upper="3.1416" effort="1.0" velocity="1.0"/>
  </joint>
  <link name="bh_finger_12_link">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.07"/><inertia ixx="3e-5" ixy="0" ixz="0" iyy="3e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><box size="0.025 0.02 0.07"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><box size="0.025 0.02 0.07"/></geometry></collision>
  </link>
  <joint name="bh_j12_joint" type="revolute">
    <parent link="bh_finger_11_link"/>
    <child link="bh_finger_12_link"/>
    <origin xyz="0 0 0.01" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="2.4435" effort="2.0" velocity="2.0"/>
  </joint>
  <link name="bh_finger_13_link">
    <inertial><origin xyz="0 0 0.028"/><mass value="0.05"/><inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.028"/><geometry><box size="0.025 0.018 0.056"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><box size="0.025 0.018 0.056"/></geometry></collision>
  </link>
  <joint name="bh_j13_joint" type="revolute">
    <parent link="bh_finger_12_link"/>
    <child link="bh_finger_13_link"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.8145" effort="2.0" velocity="0.67"/>
    <mimic joint="bh_j12_joint" multiplier="0.3333" offset="0"/>
  </joint>

  <link name="bh_finger_21_link">
    <inertial><mass value="0.05"/><inertia ixx="1e-5" ixy="0" ixz="0" iyy="1e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.005"/><geometry><cylinder radius="0.0125" length="0.01"/></geometry><material name="dark"/></visual>
  </link>
  <joint name="bh_j21_joint" type="revolute">
    <parent link="bh_base_link"/>
    <child link="bh_finger_21_link"/>
    <origin xyz="-0.025 0.19 0.08" rpy="0 0 0"/>
    <axis xyz="0 0 -1"/>
    <limit lower="0" upper="3.1416" effort="1.0" velocity="1.0"/>
    <mimic joint="bh_j11_joint" multiplier="1" offset="0"/>
  </joint>
  <link name="bh_finger_22_link">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.07"/><inertia ixx="3e-5" ixy="0" ixz="0" iyy="3e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><box size="0.025 0.02 0.07"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><box size="0.025 0.02 0.07"/></geometry></collision>
  </link>
  <joint name="bh_j22_joint" type="revolute">
    <parent link="bh_finger_21_link"/>
    <child link="bh_finger_22_link"/>
    <origin xyz="0 0 0.01" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="2.4435" effort="2.0" velocity="2.0"/>
  </joint>
  <link name="bh_finger_23_link">
    <inertial><origin xyz="0 0 0.028"/><mass value="0.05"/><inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.028"/><geometry><box size="0.025 0.018 0.056"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><box size="0.025 0.018 0.056"/></geometry></collision>
  </link>
  <joint name="bh_j23_joint" type="revolute">
    <parent link="bh_finger_22_link"/>
    <child link="bh_finger_23_link"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <axis xyz="1 0 0"/>
    <limit lower="0" upper="0.8145" effort="2.0" velocity="0.67"/>
    <mimic joint="bh_j22_joint" multiplier="0.3333" offset="0"/>
  </joint>

  <!-- Finger 3 (-y): no spread joint, it closes towards +y. -->
  <link name="bh_finger_32_link">
    <inertial><origin xyz="0 0 0.035"/><mass value="0.07"/><inertia ixx="3e-5" ixy="0" ixz="0" iyy="3e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.035"/><geometry><box size="0.025 0.02 0.07"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.035"/><geometry><box size="0.025 0.02 0.07"/></geometry></collision>
  </link>
  <joint name="bh_j32_joint" type="revolute">
    <parent link="bh_base_link"/>
    <child link="bh_finger_32_link"/>
    <origin xyz="0 -0.19 0.09" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="2.4435" effort="2.0" velocity="2.0"/>
  </joint>
  <link name="bh_finger_33_link">
    <inertial><origin xyz="0 0 0.028"/><mass value="0.05"/><inertia ixx="2e-5" ixy="0" ixz="0" iyy="2e-5" iyz="0" izz="1e-5"/></inertial>
    <visual><origin xyz="0 0 0.028"/><geometry><box size="0.025 0.018 0.056"/></geometry><material name="dark"/></visual>
    <collision><origin xyz="0 0 0.028"/><geometry><box size="0.025 0.018 0.056"/></geometry></collision>
  </link>
  <joint name="bh_j33_joint" type="revolute">
    <parent link="bh_finger_32_link"/>
    <child link="bh_finger_33_link"/>
    <origin xyz="0 0 0.07" rpy="0 0 0"/>
    <axis xyz="-1 0 0"/>
    <limit lower="0" upper="0.8145" effort="2.0" velocity="0.67"/>
    <mimic joint="bh_j32_joint" multiplier="0.3333" offset="0"/>
  </joint>
</robot>

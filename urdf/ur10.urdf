<?xml version="1.0"?>
<!--
  Universal Robots UR10 (CB3) for the rock-and-walk twin: kinematics, inertia, limits, primitive shapes.

  PROVENANCE (every number below carries a tag):
    [K]  kinematics: the UR10 DH parameters (docs/sources.md s5; UniversalRobots/Universal_Robots_ROS2_Description
         config/ur10/default_kinematics.yaml, same values as ros-industrial/universal_robot ur_description):
           d1 0.1273, a2 -0.612, a3 -0.5723, d4 0.163941, d5 0.1157, d6 0.0922 m,
           alpha pi/2, 0, 0, pi/2, -pi/2, 0.
         The joint origins follow the ROS ur_macro.xacro grouping of those DH parameters: joint i's origin is
         Tx(a_{i-1}) Rx(alpha_{i-1}) Tz(d_i) expressed as xyz/rpy, so each *_link frame is DH frame (i-1) turned
         by q_i and shifted by d_i, and wrist_3_link == DH frame 6 == the UR tool flange == tool0.
         ROS's yaml carries residuals like z = -2.37e-11 m from a numerical conversion; they are written here
         as exact zeros so the URDF matches the DH parameters exactly.
    [I]  inertia: Universal_Robots_ROS2_Description config/ur10/physical_parameters.yaml ("extracted from
         URSim"): masses, centres of mass in the link frames, full inertia tensors (kg m^2) about the centre of
         mass, expressed in an inertial frame rotated by the yaml's rpy (shoulder roll pi/2, wrist_1 roll pi/2,
         wrist_2 roll -pi/2, others 0). Base mass 4.0 kg is flagged "might be incorrect" upstream; its tensor is
         ROS's solid cylinder r 0.075 m, length 0.038 m: ixx = iyy = m (3 r^2 + l^2) / 12, izz = m r^2 / 2.
    [L]  limits: Universal_Robots_ROS2_Description config/ur10/joint_limits.yaml (UR10 CB3 user manual v3.13,
         UR support article "Max. joint torques"): position +-360 deg, velocity 120 deg/s (pan, lift) and
         180 deg/s (elbow, wrists), effort 330, 330, 150, 56, 56, 56 N m.
         ELBOW: limited to +-pi here, as ROS does. Reasons: (1) the real elbow cannot physically turn beyond about
         +-pi (the shoulder-lift housing is in the way; ros-industrial/universal_robot issue 265); (2) every
         closed-form IK branch gives |q3| <= pi (q3 = +-acos(...)), so no reachable pose needs more; (3) PyBullet
         enforces URDF limits with a joint-limit constraint, so a tighter limit catches commands the real arm
         could not execute without self-collision. The other joints keep the controller's +-2 pi.
    [G]  geometry: primitive stand-ins (cylinders) for the ur_description meshes, APPROXIMATE envelopes (+-2 cm):
         joint housings r 0.075 m (base, shoulder), 0.06 m (elbow), 0.046 m (wrists); tubes r 0.06 m (upper
         arm), 0.045 m (forearm); base footprint r 0.09 m. Tube planes along the joint-2 axis from the
         ur_description visual offsets: upper arm at z = 0.220941 m (shoulder_offset), forearm at z = 0.049 m
         (= d4 - 0.1149, the wrist_1 visual offset); wrist housings reach back by the wrist visual offsets
         (0.1149, 0.1158, 0.0922 m). Shapes do not affect the inertia (the file's inertia is used:
         load with URDF_USE_INERTIA_FROM_FILE).
    [P]  PyBullet: frames that ROS leaves without <inertial> (base_link, base, flange, tool0) get an explicit
         zero mass here; otherwise PyBullet 3.2.7 gives each 1 kg and unit inertia (and prints a warning),
         which would hang 2 kg of phantom payload on the wrist. Joint damping and friction 0 (docs/sources.md s6).

  FRAMES: base_link is the REP-103 mounting frame (x forward); base_link_inertia and base are base_link turned
  by pi about z, i.e. the UR controller's Base frame (DH frame 0). tool0 in base equals UR's own forward
  kinematics (get_actual_tcp_pose with a zero TCP offset).
-->
<robot name="ur10">
  <material name="ur_grey"><color rgba="0.7 0.7 0.7 1.0"/></material>
  <material name="ur_blue"><color rgba="0.26 0.48 0.71 1.0"/></material>

  <!-- ===================================== links ===================================== -->
  <link name="base_link">
    <!-- [P] explicit zero mass (fixed root) -->
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>

  <link name="base_link_inertia">
    <!-- [I] mass 4.0 (uncertain upstream); tensor: solid cylinder r 0.075, l 0.038 -->
    <inertial>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <mass value="4.0"/>
      <inertia ixx="0.0061063333" ixy="0" ixz="0" iyy="0.0061063333" iyz="0" izz="0.01125"/>
    </inertial>
    <!-- [G] base housing: footprint r 0.09, from the mounting face up 0.07 -->
    <visual>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.07"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.035" rpy="0 0 0"/>
      <geometry><cylinder radius="0.09" length="0.07"/></geometry>
    </collision>
  </link>

  <link name="shoulder_link">
    <!-- [I] m 7.1, cog (0.021, -0.027, 0), inertial frame roll pi/2 -->
    <inertial>
      <origin xyz="0.021 -0.027 0" rpy="1.570796326794897 0 0"/>
      <mass value="7.1"/>
      <inertia ixx="0.03408" ixy="0.00002" ixz="-0.00425" iyy="0.03529" iyz="0.00008" izz="0.02156"/>
    </inertial>
    <!-- [G] joint-1 housing about z (frame is at the shoulder axis height d1) -->
    <visual>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.12"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.12"/></geometry>
    </collision>
    <!-- [G] joint-2 housing along -y (the shoulder-lift axis), y from -0.02 to -0.16 -->
    <visual>
      <origin xyz="0 -0.09 0" rpy="1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.075" length="0.14"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 -0.09 0" rpy="1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.075" length="0.14"/></geometry>
    </collision>
  </link>

  <link name="upper_arm_link">
    <!-- [I] m 12.7, cog (-0.232, 0, 0.158), no inertial-frame rotation -->
    <inertial>
      <origin xyz="-0.232 0 0.158" rpy="0 0 0"/>
      <mass value="12.7"/>
      <inertia ixx="0.02814" ixy="0.00005" ixz="-0.01561" iyy="0.77068" iyz="0.00002" izz="0.76943"/>
    </inertial>
    <!-- [G] shoulder-end cap about z, centred on the tube plane z = 0.220941 -->
    <visual>
      <origin xyz="0 0 0.220941" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.10"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 0.220941" rpy="0 0 0"/>
      <geometry><cylinder radius="0.075" length="0.10"/></geometry>
    </collision>
    <!-- [G] tube along x from the shoulder (x 0) to the elbow (x = a2 = -0.612) -->
    <visual>
      <origin xyz="-0.306 0 0.220941" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.06" length="0.612"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.306 0 0.220941" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.06" length="0.612"/></geometry>
    </collision>
    <!-- [G] elbow housing about z at x = a2, z from 0.02 (forearm side) to 0.26 -->
    <visual>
      <origin xyz="-0.612 0 0.14" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.24"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="-0.612 0 0.14" rpy="0 0 0"/>
      <geometry><cylinder radius="0.06" length="0.24"/></geometry>
    </collision>
  </link>

  <link name="forearm_link">
    <!-- [I] m 4.27, cog (-0.3323, 0, 0.068), no inertial-frame rotation -->
    <inertial>
      <origin xyz="-0.3323 0 0.068" rpy="0 0 0"/>
      <mass value="4.27"/>
      <inertia ixx="0.01014" ixy="0.00008" ixz="0.00916" iyy="0.30928" iyz="0.0" izz="0.30646"/>
    </inertial>
    <!-- [G] tube along x from the elbow to the wrist-1 axis (x = a3 = -0.5723), plane z = 0.049 -->
    <visual>
      <origin xyz="-0.28615 0 0.049" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.045" length="0.5723"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="-0.28615 0 0.049" rpy="0 1.570796326794897 0"/>
      <geometry><cylinder radius="0.045" length="0.5723"/></geometry>
    </collision>
  </link>

  <link name="wrist_1_link">
    <!-- [I] m 2.0, cog (0, -0.018, 0.007), inertial frame roll pi/2 -->
    <inertial>
      <origin xyz="0 -0.018 0.007" rpy="1.570796326794897 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00296" ixy="-0.00001" ixz="0.0" iyy="0.00222" iyz="-0.00024" izz="0.00258"/>
    </inertial>
    <!-- [G] wrist-1 housing about z, from the forearm plane (z -0.1149) to the wrist-2 axis (z 0) -->
    <visual>
      <origin xyz="0 0 -0.0575" rpy="0 0 0"/>
      <geometry><cylinder radius="0.046" length="0.115"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.0575" rpy="0 0 0"/>
      <geometry><cylinder radius="0.046" length="0.115"/></geometry>
    </collision>
  </link>

  <link name="wrist_2_link">
    <!-- [I] m 2.0, cog (0, 0.018, -0.007), inertial frame roll -pi/2 -->
    <inertial>
      <origin xyz="0 0.018 -0.007" rpy="-1.570796326794897 0 0"/>
      <mass value="2.0"/>
      <inertia ixx="0.00296" ixy="-0.00001" ixz="0.0" iyy="0.00222" iyz="-0.00024" izz="0.00258"/>
    </inertial>
    <!-- [G] wrist-2 housing about z, from the wrist-1 axis (z -0.1158) to the wrist-3 axis (z 0) -->
    <visual>
      <origin xyz="0 0 -0.058" rpy="0 0 0"/>
      <geometry><cylinder radius="0.046" length="0.116"/></geometry>
      <material name="ur_blue"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.058" rpy="0 0 0"/>
      <geometry><cylinder radius="0.046" length="0.116"/></geometry>
    </collision>
    <!-- [G] wrist-3 stator along +y (the wrist-3 axis), y from 0 to 0.0622 (flange rotor is wrist_3_link) -->
    <visual>
      <origin xyz="0 0.0311 0" rpy="-1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.046" length="0.0622"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0.0311 0" rpy="-1.570796326794897 0 0"/>
      <geometry><cylinder radius="0.046" length="0.0622"/></geometry>
    </collision>
  </link>

  <link name="wrist_3_link">
    <!-- [I] m 0.365, cog (0, 0, -0.026), no inertial-frame rotation -->
    <inertial>
      <origin xyz="0 0 -0.026" rpy="0 0 0"/>
      <mass value="0.365"/>
      <inertia ixx="0.00040" ixy="0.0" ixz="0.0" iyy="0.00041" iyz="0.0" izz="0.00034"/>
    </inertial>
    <!-- [G] flange rotor, z from -0.03 to the flange face (z 0) -->
    <visual>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.03"/></geometry>
      <material name="ur_grey"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.015" rpy="0 0 0"/>
      <geometry><cylinder radius="0.045" length="0.03"/></geometry>
    </collision>
  </link>

  <link name="base">
    <!-- ROS-Industrial 'base': the UR controller's Base frame. [P] zero mass -->
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="flange">
    <!-- ROS-Industrial 'flange' (x out of the flange). [P] zero mass -->
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>
  <link name="tool0">
    <!-- ROS-Industrial 'tool0' (z out of the flange) == wrist_3_link == DH frame 6. [P] zero mass -->
    <inertial><mass value="0"/><inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/></inertial>
  </link>

  <!-- ===================================== joints ==================================== -->
  <!-- base_link is REP-103 aligned (x forward); the controller's frames have x backwards: turn pi about z -->
  <joint name="base_link-base_link_inertia" type="fixed">
    <parent link="base_link"/>
    <child link="base_link_inertia"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- [K] origin Tz(d1); [L] +-2pi, 2.0943951 rad/s (120 deg/s), 330 N m -->
  <joint name="shoulder_pan_joint" type="revolute">
    <parent link="base_link_inertia"/>
    <child link="shoulder_link"/>
    <origin xyz="0 0 0.1273" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330.0" velocity="2.0943951023931953"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <!-- [K] origin Rx(alpha1 = pi/2); [L] +-2pi, 2.0943951 rad/s (120 deg/s), 330 N m -->
  <joint name="shoulder_lift_joint" type="revolute">
    <parent link="shoulder_link"/>
    <child link="upper_arm_link"/>
    <origin xyz="0 0 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="330.0" velocity="2.0943951023931953"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <!-- [K] origin Tx(a2 = -0.612); [L] +-pi (see ELBOW above), 3.1415927 rad/s (180 deg/s), 150 N m -->
  <joint name="elbow_joint" type="revolute">
    <parent link="upper_arm_link"/>
    <child link="forearm_link"/>
    <origin xyz="-0.612 0 0" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-3.141592653589793" upper="3.141592653589793" effort="150.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <!-- [K] origin Tx(a3 = -0.5723) Tz(d4 = 0.163941); [L] +-2pi, 3.1415927 rad/s, 56 N m -->
  <joint name="wrist_1_joint" type="revolute">
    <parent link="forearm_link"/>
    <child link="wrist_1_link"/>
    <origin xyz="-0.5723 0 0.163941" rpy="0 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <!-- [K] origin Rx(alpha4 = pi/2) Tz(d5 = 0.1157) = xyz (0, -d5, 0), rpy (pi/2, 0, 0); [L] +-2pi, 3.1415927 rad/s, 56 N m -->
  <joint name="wrist_2_joint" type="revolute">
    <parent link="wrist_1_link"/>
    <child link="wrist_2_link"/>
    <origin xyz="0 -0.1157 0" rpy="1.570796326794897 0 0"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <!-- [K] origin Rx(alpha5 = -pi/2) Tz(d6 = 0.0922) = xyz (0, d6, 0); ROS writes Rx(-pi/2) as rpy (pi/2, pi, pi);
       [L] +-2pi, 3.1415927 rad/s, 56 N m -->
  <joint name="wrist_3_joint" type="revolute">
    <parent link="wrist_2_link"/>
    <child link="wrist_3_link"/>
    <origin xyz="0 0.0922 0" rpy="1.570796326794897 3.141592653589793 3.141592653589793"/>
    <axis xyz="0 0 1"/>
    <limit lower="-6.283185307179586" upper="6.283185307179586" effort="56.0" velocity="3.141592653589793"/>
    <dynamics damping="0" friction="0"/>
  </joint>

  <!-- ROS-Industrial base_link -> base: pi about z (the UR controller's Base frame) -->
  <joint name="base_link-base_fixed_joint" type="fixed">
    <parent link="base_link"/>
    <child link="base"/>
    <origin xyz="0 0 0" rpy="0 0 3.141592653589793"/>
  </joint>

  <!-- ROS-Industrial wrist_3 -> flange: rpy (0, -pi/2, -pi/2) -->
  <joint name="wrist_3-flange" type="fixed">
    <parent link="wrist_3_link"/>
    <child link="flange"/>
    <origin xyz="0 0 0" rpy="0 -1.570796326794897 -1.570796326794897"/>
  </joint>

  <!-- ROS-Industrial flange -> tool0: rpy (pi/2, 0, pi/2); together with wrist_3-flange this is the identity -->
  <joint name="flange-tool0" type="fixed">
    <parent link="flange"/>
    <child link="tool0"/>
    <origin xyz="0 0 0" rpy="1.570796326794897 0 1.570796326794897"/>
  </joint>
</robot>

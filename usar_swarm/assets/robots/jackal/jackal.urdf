<?xml version="1.0"?>
<!--
  Clearpath Jackal UGV for usar-swarm, written for this project from the published datasheet
  (overall 0.508 x 0.430 x 0.250 m, 17 kg, wheel radius 0.098 m, track 0.376 m, wheelbase
  0.262 m) and the seed thesis' sensor mounts (section 5.1.2): VLP-16 at (0.12, 0, 0.05) and
  ZED2 at (0.25, 0, 0.132) relative to the base.

  Frame convention: base_link is at the WHEEL-AXLE HEIGHT, midway between the four wheel
  centres (x forward, y left, z up). Resting on flat ground the base origin is 0.098 m (one
  wheel radius) above the ground. Wheel joints therefore sit at z = 0, which keeps the
  skid-steer kinematics free of offsets.

  Envelope (all collision shapes): x -0.243 .. 0.265 (0.508, camera at the front), y +-0.215
  (0.430, outer wheel faces), z -0.098 .. 0.1485 (0.2465, ground to camera top).
  Chassis collision box 0.486 x 0.300 x 0.072 m, 0.040 m ground clearance; its top
  (z = 0.014) is where the VLP-16 housing sits, so the lidar's optical centre is outside
  every collision shape of the robot. The lidar has no collision shape of its own so that
  rays cast from its centre do not start inside the robot.

  Masses: chassis 14.096 + 4 wheels x 0.477 + VLP-16 0.830 + ZED2 0.166 = 17.000 kg.
  Frame-only links (imu_link, zed2_left_camera, zed2_right_camera) carry no mass.
  zed2_left_camera / zed2_right_camera are the optical centres, 0.06 m either side of the
  ZED2 body (baseline 0.12 m); the simulator's camera link is the left one.
-->
<robot name="jackal">
  <material name="body"><color rgba="0.15 0.15 0.15 1"/></material>
  <material name="yellow"><color rgba="0.95 0.75 0.05 1"/></material>
  <material name="tyre"><color rgba="0.05 0.05 0.05 1"/></material>
  <material name="sensor"><color rgba="0.35 0.35 0.38 1"/></material>

  <link name="base_link">
    <inertial>
      <mass value="14.096"/>
      <origin xyz="0 0 -0.022"/>
      <!-- solid box 0.486 x 0.300 x 0.072 -->
      <inertia ixx="0.11181" ixy="0" ixz="0" iyy="0.28354" iyz="0" izz="0.38317"/>
    </inertial>
    <visual>
      <origin xyz="0 0 -0.022"/>
      <geometry><box size="0.486 0.300 0.072"/></geometry>
      <material name="body"/>
    </visual>
    <visual>
      <!-- yellow fenders over the wheels -->
      <origin xyz="0 0 0.006"/>
      <geometry><box size="0.420 0.432 0.016"/></geometry>
      <material name="yellow"/>
    </visual>
    <collision>
      <origin xyz="0 0 -0.022"/>
      <geometry><box size="0.486 0.300 0.072"/></geometry>
    </collision>
  </link>

  <link name="front_left_wheel_link">
    <inertial>
      <mass value="0.477"/>
      <origin xyz="0 0 0"/>
      <!-- solid cylinder r 0.098, width 0.054; its axis is y -->
      <inertia ixx="0.001261" ixy="0" ixz="0" iyy="0.002291" iyz="0" izz="0.001261"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
    </collision>
  </link>
  <joint name="front_left_wheel" type="continuous">
    <parent link="base_link"/>
    <child link="front_left_wheel_link"/>
    <origin xyz="0.131 0.188 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="rear_left_wheel_link">
    <inertial>
      <mass value="0.477"/>
      <origin xyz="0 0 0"/>
      <!-- solid cylinder r 0.098, width 0.054; its axis is y -->
      <inertia ixx="0.001261" ixy="0" ixz="0" iyy="0.002291" iyz="0" izz="0.001261"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
    </collision>
  </link>
  <joint name="rear_left_wheel" type="continuous">
    <parent link="base_link"/>
    <child link="rear_left_wheel_link"/>
    <origin xyz="-0.131 0.188 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="front_right_wheel_link">
    <inertial>
      <mass value="0.477"/>
      <origin xyz="0 0 0"/>
      <!-- solid cylinder r 0.098, width 0.054; its axis is y -->
      <inertia ixx="0.001261" ixy="0" ixz="0" iyy="0.002291" iyz="0" izz="0.001261"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
    </collision>
  </link>
  <joint name="front_right_wheel" type="continuous">
    <parent link="base_link"/>
    <child link="front_right_wheel_link"/>
    <origin xyz="0.131 -0.188 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="rear_right_wheel_link">
    <inertial>
      <mass value="0.477"/>
      <origin xyz="0 0 0"/>
      <!-- solid cylinder r 0.098, width 0.054; its axis is y -->
      <inertia ixx="0.001261" ixy="0" ixz="0" iyy="0.002291" iyz="0" izz="0.001261"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
      <material name="tyre"/>
    </visual>
    <collision>
      <origin xyz="0 0 0" rpy="1.5708 0 0"/>
      <geometry><cylinder radius="0.098" length="0.054"/></geometry>
    </collision>
  </link>
  <joint name="rear_right_wheel" type="continuous">
    <parent link="base_link"/>
    <child link="rear_right_wheel_link"/>
    <origin xyz="-0.131 -0.188 0" rpy="0 0 0"/>
    <axis xyz="0 1 0"/>
  </joint>

  <link name="imu_link">
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="imu_joint" type="fixed">
    <parent link="base_link"/>
    <child link="imu_link"/>
    <origin xyz="0 0 0" rpy="0 0 0"/>
  </joint>

  <!-- Velodyne VLP-16: the link origin is the optical centre, mid-height of the housing. -->
  <link name="velodyne">
    <inertial>
      <mass value="0.830"/>
      <origin xyz="0 0 0"/>
      <inertia ixx="0.000908" ixy="0" ixz="0" iyy="0.000908" iyz="0" izz="0.001105"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><cylinder radius="0.0516" length="0.0717"/></geometry>
      <material name="sensor"/>
    </visual>
  </link>
  <joint name="velodyne_joint" type="fixed">
    <parent link="base_link"/>
    <child link="velodyne"/>
    <origin xyz="0.12 0 0.05" rpy="0 0 0"/>
  </joint>

  <!-- ZED2 stereo camera body (0.030 x 0.175 x 0.033) on a bracket at the front. -->
  <link name="zed2">
    <inertial>
      <mass value="0.166"/>
      <origin xyz="0 0 0"/>
      <inertia ixx="0.0004387" ixy="0" ixz="0" iyy="0.0000275" iyz="0" izz="0.0004361"/>
    </inertial>
    <visual>
      <origin xyz="0 0 0"/>
      <geometry><box size="0.030 0.175 0.033"/></geometry>
      <material name="sensor"/>
    </visual>
    <visual>
      <!-- bracket from the chassis top (z = 0.014 in base_link) to the camera's underside -->
      <origin xyz="-0.005 0 -0.06725"/>
      <geometry><box size="0.020 0.040 0.1015"/></geometry>
      <material name="body"/>
    </visual>
    <collision>
      <origin xyz="0 0 0"/>
      <geometry><box size="0.030 0.175 0.033"/></geometry>
    </collision>
  </link>
  <joint name="zed2_joint" type="fixed">
    <parent link="base_link"/>
    <child link="zed2"/>
    <origin xyz="0.25 0 0.132" rpy="0 0 0"/>
  </joint>

  <link name="zed2_left_camera">
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="zed2_left_camera_joint" type="fixed">
    <parent link="zed2"/>
    <child link="zed2_left_camera"/>
    <origin xyz="0 0.06 0" rpy="0 0 0"/>
  </joint>

  <link name="zed2_right_camera">
    <inertial>
      <mass value="0"/>
      <inertia ixx="0" ixy="0" ixz="0" iyy="0" iyz="0" izz="0"/>
    </inertial>
  </link>
  <joint name="zed2_right_camera_joint" type="fixed">
    <parent link="zed2"/>
    <child link="zed2_right_camera"/>
    <origin xyz="0 -0.06 0" rpy="0 0 0"/>
  </joint>
</robot>

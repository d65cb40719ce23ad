# Clearpath Husky from the pybullet_data package: proves that any URDF loads given its drive
# joints and a sensor mount link. Values checked against pybullet_data/husky/husky.urdf: its
# root link is base_footprint (on the ground), wheel collision cylinders have radius 0.17775
# at y = +-0.2854, x = +-0.256; the collision envelope is 1.007 x 0.685 x 0.402 m; with the six
# frame-only links PyBullet gives 1 kg each, the body weighs 50.0 kg. user_rail_link (0.272, 0,
# 0.39 above the ground) is the highest mount; top_plate_link sits at the chassis origin.
name: husky
urdf: pybullet_data:husky/husky.urdf
left_wheels: [front_left_wheel, rear_left_wheel]
right_wheels: [front_right_wheel, rear_right_wheel]
wheel_radius_m: 0.17775
track_m: 0.5708
wheelbase_m: 0.512
length_m: 1.007
width_m: 0.685
height_m: 0.402
mass_kg: 50.0
lidar_link: user_rail_link
camera_link: user_rail_link
max_speed_mps: 1.0
max_yaw_rate_rps: 2.0
max_accel_mps2: 1.0
max_yaw_accel_rps2: 3.0
max_wheel_torque_nm: 60.0
skid_factor: 1.25
max_slope_deg: 20.0
max_step_m: 0.1
spawn_z_m: 0.01

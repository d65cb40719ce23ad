# Clearpath Jackal UGV as in the seed thesis (section 5.1.2): VLP-16 at (0.12, 0, 0.05) and ZED2
# at (0.25, 0, 0.132) relative to the base. Dimensions from Clearpath's datasheet.
name: jackal
urdf: jackal.urdf
left_wheels: [front_left_wheel, rear_left_wheel]
right_wheels: [front_right_wheel, rear_right_wheel]
wheel_radius_m: 0.098
track_m: 0.376
wheelbase_m: 0.262
length_m: 0.508
width_m: 0.430
height_m: 0.250
mass_kg: 17.0
lidar_link: velodyne
camera_link: zed2_left_camera
max_speed_mps: 2.0
max_yaw_rate_rps: 4.0
max_accel_mps2: 2.0
max_yaw_accel_rps2: 6.0
max_wheel_torque_nm: 20.0
max_slope_deg: 20.0
max_step_m: 0.08
spawn_z_m: 0.1
skid_factor: 1.15

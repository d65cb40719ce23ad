# Profile `seed`: the seed thesis' robots as it documents them (section 4.2), not fitted to its
# times. RTAB-Map built each robot's occupancy grid from the ZED2 in visual mode (section
# 4.2.2), so the grid here comes from the cast depth camera alone with RTAB-Map's default grid
# range; the VLP-16 still localizes (KISS-ICP) and the local planner still avoids what it sees.
# move_base drove with the Jackal's standard navigation configuration, and the radio is the
# seed's 5 m line of sight. Everything else (physics rate, lidar pattern, SLAM voxels) is the
# `training` profile's, whose times stay within 15 % of `full`'s, so the seed's 60 trials fit in
# hours.
run:
  control_dt_s: 0.2          # as training
  physics_dt_s: 0.02         # as training
  contact_every_steps: 2     # as training
sensors:
  lidar:                     # as training: localization only
    rings: 16
    horizontal_resolution: 450
    rate_hz: 5.0
    caster_threads: 1
    cast_every_steps: 2
  imu:
    enabled: false           # as training
  odom:
    rate_hz: 20.0            # as training
  depth_camera:
    # Stereolabs' ZED 2 data sheet: depth field of view 110 x 70 degrees (max), 120 mm
    # baseline, depth range 0.3 to 20 m (the model's defaults, written out here)
    enabled: true
    hfov_deg: 110.0
    vfov_deg: 70.0
    baseline_m: 0.12
    min_range_m: 0.3
    max_range_m: 20.0
    # The ZED ROS wrapper's default HD720 (1280 x 720) decimated by RTAB-Map's default
    # Grid/DepthDecimation 4: the grid sees 320 x 180 pixels
    width: 320
    height: 180
    # RTAB-Map adds a node (and its local grid) at Rtabmap/DetectionRate, 1 Hz by default
    rate_hz: 1.0
comm:
  # The seed's radio (section 5.2): 5 m range and line of sight
  model: disk_los
  range_m: 5.0
agent:
  pose_rate_hz: 5.0          # as training
  map_rate_hz: 1.0           # as training
  slam:                      # as training
    voxel_size_m: 0.75
    scan_period_s: 0.2
  mapping:
    sectors: 225             # as training
    sources: [camera]        # the grid from the ZED2 alone (RTAB-Map in visual mode)
    camera_max_range_m: 5.0  # RTAB-Map's default Grid/RangeMax (5 m)
    camera_no_return_range_m: 5.0  # a pixel without depth clears no further than Grid/RangeMax
    # RTAB-Map's Grid/PreVoxelFiltering (default true) thins the cloud at Grid/CellSize
    # (default 0.05 m) before it segments ground and obstacles and ray-traces
    camera_voxel_m: 0.05
    # RTAB-Map maps a teammate in view as it maps any obstacle (the seed's future work asks
    # for "the ability to clear moving obstacles"); the default, written out
    teammate_filter_m: 0.0
  nav:
    control_dt_s: 0.2        # as training: the command period follows the control tick
    # jackal_navigation's base_local_planner_params.yaml (params/, TrajectoryPlannerROS):
    # max_vel_x 0.5 m/s, max_vel_theta 1.57 rad/s. Its acc_lim_x 10.0 m/s^2 and acc_lim_theta
    # 20.0 rad/s^2 are above the Jackal model's own 2.0 m/s^2 and 6.0 rad/s^2, so the robot's
    # limits are the ones that bind and there is nothing to cap.
    max_speed_mps: 0.5
    max_yaw_rate_rps: 1.57

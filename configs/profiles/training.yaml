# Profile `training`: what deep-RL training runs use; coarser and slower everywhere the policy
# does not look, so that a team runs many times faster than real time while coverage and
# exploration time stay close to the `full` profile's (issue 8: within 15 %).
# `usar-swarm bench` runs (b) 4 robots in the 30 x 30 m world with it.
run:
  # One decision every 0.2 s: MADE-Net's policy acts far slower than that, the DWA copes
  # (0.16 m of travel per tick at the wander speed, against a 1 m clearance).
  control_dt_s: 0.2
  # Physics at 100 Hz: the skid-steer tracks commands as at 200 Hz (tests/unit/test_robot.py)
  # and the world's per-step work (drive, step, lidar slice, odometry) halves.
  physics_dt_s: 0.01
sensors:
  lidar:
    # 16 rings kept (ground and step classification needs the vertical spacing); 450 columns
    # are 0.8 degrees, 14 cm apart at 10 m, so a 0.35 m traffic cone still gets two columns.
    # A quarter of the columns at half the rate: 1/8 of the full profile's rays.
    rings: 16
    horizontal_resolution: 450
    rate_hz: 5.0
  imu:
    enabled: false  # no agent reads the IMU; it costs the world 100 messages/s a robot
agent:
  pose_rate_hz: 5.0  # one estimate per scan
  map_rate_hz: 0.5  # the local map for the world's metrics; the team exchange has its own rate
  slam:
    # 0.75 m voxels were as accurate as 0.5 m in the SLAM bench's 30 m world and faster;
    # the scan period follows the 5 Hz lidar.
    voxel_size_m: 0.75
    scan_period_s: 0.2
  mapping:
    sectors: 225  # ground chain: two columns per sector, as in the full profile
  nav:
    control_dt_s: 0.2  # the DWA's command period follows the control tick

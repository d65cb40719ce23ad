# Profile `training`: what deep-RL training runs use; coarser and slower everywhere the policy
# does not look, so that a team runs many times faster than real time while coverage and
# exploration time stay within 15 % of the `full` profile's.
# `usar-swarm bench` runs (b) 4 robots in the 30 x 30 m world with it.
run:
  # One decision every 0.2 s: MADE-Net's policy acts far slower than that, the DWA copes
  # (0.16 m of travel per tick at the wander speed, against a 1 m clearance).
  control_dt_s: 0.2
  # Physics at 50 Hz: the skid-steer still tracks commands as at 200 Hz, within 0.03 m/s and
  # 0.05 rad/s (tests/unit/test_robot.py), and the world's per-step work (drive, step, caster
  # refresh, lidar slice, contacts) is a quarter of the full profile's. At 40 Hz a slow turn in
  # place lags its command by a third.
  physics_dt_s: 0.02
  # Collisions counted every second step (25 Hz): a bump lasts longer than 40 ms
  contact_every_steps: 2
sensors:
  lidar:
    # 16 rings kept (ground and step classification needs the vertical spacing); 450 columns
    # are 0.8 degrees, 14 cm apart at 10 m, so a 0.35 m traffic cone still gets two columns.
    # A quarter of the columns at half the rate: 1/8 of the full profile's rays.
    rings: 16
    horizontal_resolution: 450
    rate_hz: 5.0
    # One thread: the agents keep both cores busy, and splitting a step's 2,880 rays over two
    # threads cost the world's main thread more in hand-offs than it saved (RTF 4.1 against 9.0)
    caster_threads: 1
    # The columns due are cast every second physics step (5 casts a sweep), each column turned
    # to the heading it fired at: a third fewer calls into the caster, same rays
    cast_every_steps: 2
  imu:
    enabled: false  # no agent reads the IMU; it costs the world 100 messages/s a robot
  odom:
    rate_hz: 20.0  # four samples per scan to deskew and seed ICP with; each is a message
agent:
  pose_rate_hz: 5.0  # one estimate per scan
  # The local map for the world's coverage, as often as in `full`: at 0.5 Hz the times to 95 %
  # would come in whole pairs of seconds (the team exchange has its own rate)
  map_rate_hz: 1.0
  slam:
    # 0.75 m voxels are as accurate as 0.5 m in the SLAM bench's 30 m world, and faster;
    # the scan period follows the 5 Hz lidar.
    voxel_size_m: 0.75
    scan_period_s: 0.2
  mapping:
    sectors: 225  # ground chain: two columns per sector, as in the full profile
    # Free space between the 450 columns, at the full profile's 0.2-degree spacing
    # (robot_agent/mapping/gapfill.py): beyond 7 m the columns leave unknown wedges between
    # them; filled, 3 robots explore a 20x20 world about 10 % sooner (4 worlds x 3 starts)
    gap_fill_deg: 0.2
  nav:
    control_dt_s: 0.2  # the DWA's command period follows the control tick
  explore:
    # The navigator's grid from each frontier search, not every 0.5 s on its own: one update
    # of the map's derived layers for both. Over seed_table4's training rows (60 trials,
    # docs/experiments/training_layers) behaviour CPU fell 26 % and the agent's 15 %; all
    # reached 95 %, in 532 s summed against 578, ATE 0.81 % against 0.83.
    nav_grid_on_plan: true

# Profile `full`: the seed thesis' sensor setup, written out so that a run config saying
# otherwise is overridden. A VLP-16 (16 rings x 1800 columns, 0.2 degrees) at 10 Hz, a control
# tick of 0.1 s, 10 Hz pose estimates and a 1 Hz local map, KISS-ICP on 0.5 m voxels.
# `usar-swarm bench` runs (a) 6 robots in the 40 x 40 m world with it.
run:
  control_dt_s: 0.1
sensors:
  lidar:
    rings: 16
    horizontal_resolution: 1800
    rate_hz: 10.0
agent:
  pose_rate_hz: 10.0
  map_rate_hz: 1.0
  slam:
    voxel_size_m: 0.5
    scan_period_s: 0.1
  mapping:
    sectors: 900  # ground chain: two columns per sector
  nav:
    control_dt_s: 0.1

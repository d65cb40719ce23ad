# `usar-swarm eval nav`: seeded start/goal pairs in a cluttered 30x30 m world, with the truth
# map as a prior (known) and from nothing (unknown), 1 robot and 4 robots whose paths cross.
# Lockstep, so that the agents' timing does not depend on how busy the machine is; noise on.
# run.duration_s is set per trial by the eval (a time budget per leg); the value here is unused.
run:
  name: eval-nav
  seed: 7
  mode: lockstep
  duration_s: 600
world:
  size_m: [30, 30]
  obstacles:
    density: 0.06
robots:
  model: jackal
comm:
  model: disk_los
  range_m: 5.0
# The lidar and SLAM of the `training` profile (16 x 450 at 5 Hz, 0.75 m voxels): a 4-robot
# team in lockstep runs several times faster than with the full VLP-16 pattern, and navigation
# reads only the scan's obstacle points near the robot. The control tick stays at 0.1 s.
sensors:
  lidar:
    rings: 16
    horizontal_resolution: 450
    rate_hz: 5.0
agent:
  pose_rate_hz: 5.0
  slam:
    voxel_size_m: 0.75
    scan_period_s: 0.2
  mapping:
    sectors: 225

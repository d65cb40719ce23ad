# `usar-swarm eval slam`: one Jackal drives 100+ m of waypoints through a cluttered 30x30 m
# world with sensor noise on (3 cm lidar, wheel slip), in lockstep.
run:
  name: eval-slam
  seed: 4
  mode: lockstep
  duration_s: 600
world:
  size_m: [30, 30]
  obstacles:
    density: 0.07
robots:
  count: 1
  start: bottom_left

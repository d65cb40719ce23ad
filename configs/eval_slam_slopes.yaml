# `usar-swarm eval slam configs/eval_slam_slopes.yaml`: as eval_slam.yaml on hills up to 30
# degrees (the Jackal climbs 20): steep cells must come out not traversable.
run:
  name: eval-slam-slopes
  seed: 4
  mode: lockstep
  duration_s: 600
world:
  size_m: [30, 30]
  obstacles:
    density: 0.06
  terrain:
    max_slope_deg: 30
    feature_size_m: 5.0
robots:
  count: 1
  start: bottom_left

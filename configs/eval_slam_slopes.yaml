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
agent:
  nav:
    # A waypoint not reached in this time (plus 10 s per metre of straight line) is given up
    # as a user would, so one bad waypoint cannot use up the eval's 600 s
    goal_timeout_s: 60
    goal_timeout_per_m: 10

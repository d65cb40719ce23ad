# A small world for the policy interface's tests: two robots, lockstep, a light lidar.
run:
  name: policy12
  seed: 2
  mode: lockstep
  duration_s: 120
  lockstep_timeout_s: 30
world:
  size_m: [12, 12]
  obstacles:
    density: 0.05
robots:
  count: 2
  model: jackal
  start: bottom_left
sensors:
  lidar:
    horizontal_resolution: 450
    rate_hz: 10
  imu:
    enabled: false
agent:
  behaviour: policy
  policy:
    cell_m: 1.0
    candidates: 4
    decision_timeout_s: 20

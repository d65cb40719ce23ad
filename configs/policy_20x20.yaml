# The seed's 20x20 m world driven by an external policy (docs/policy.md): every robot asks
# for its goals over usar/w0/robot/<r>/obs and waits for usar/w0/robot/<r>/goal. Lockstep, so
# the simulation waits for the policy at each decision.
#   usar-swarm run configs/policy_20x20.yaml --until-coverage 0.95 --time-limit 900
#   python examples/greedy_policy.py --connect tcp/127.0.0.1:<port printed by run> --world w0
run:
  name: policy20
  seed: 1
  mode: lockstep
  duration_s: 600
  lockstep_timeout_s: 30  # longer than agent.policy.decision_timeout_s
world:
  size_m: [20, 20]
  obstacles:
    density: 0.06
robots:
  count: 3
  model: jackal
  start: bottom_left
comm:
  model: disk_los
  range_m: 5.0
sensors:
  lidar:
    horizontal_resolution: 900
agent:
  behaviour: policy
  policy:
    cell_m: 1.0
    candidates: 4
    decision_timeout_s: 20

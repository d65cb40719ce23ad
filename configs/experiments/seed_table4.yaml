# The seed thesis' experiment (section 5.2, Table 4 and Figure 21): 4 world sizes x 2..6 robots
# x 3 starts = 60 trials, exploration time to 95 % of the reachable floor, with the seed's 5 m
# line-of-sight radio and our decentralized frontier explorer standing in for MADE-Net.
# The matrix runs on the `training` profile; the 20 and 30 m rows again on `full` (30 trials),
# to show that the training profile's times are the full sensor setup's.
#
#   usar-swarm experiment configs/experiments/seed_table4.yaml --dry-run
#   usar-swarm experiment configs/experiments/seed_table4.yaml --only world=20,robots=3
#   usar-swarm experiment configs/experiments/seed_table4.yaml            # all 90; resumable
#   usar-swarm experiment configs/experiments/seed_table4.yaml --report-only
name: seed_table4
description: the seed's 60 trials (Table 4), disk + line-of-sight radio, frontier explorer
worlds:
  # time limit: twice the seed's slowest cell of the row
  20: {config: ../world_20x20.yaml, time_limit_s: 600}
  30: {config: ../world_30x30.yaml, time_limit_s: 1300}
  40: {config: ../world_40x40.yaml, time_limit_s: 2400}
  60: {config: ../world_60x60.yaml, time_limit_s: 5700}
robots: [2, 3, 4, 5, 6]
starts: [bottom_left, top_right, middle]
profiles:
  training: {}             # every row
  full: {worlds: [20, 30]}
coverage_target: 0.95
seed:
  base: 1
  rule: same_world  # one world per size: team sizes and starts explore the same map
overrides:
  run.mode: lockstep     # the same seed gives the same trial, however loaded the machine is
  comm.model: disk_los
  comm.range_m: 5.0
  agent.behaviour: explore
reference:
  source: "seed thesis, Table 4 (seconds, mean of the 3 starts; 95 % of its trials completed)"
  completion_rate: 0.95
  times_s:
    20: {2: 294, 3: 241.7, 4: 195.3, 5: 159.7, 6: 161.3}
    30: {2: 643, 3: 470.7, 4: 400.7, 5: 300.7, 6: 299}
    40: {2: 1198.7, 3: 774, 4: 617.7, 5: 579.3, 6: 565}
    60: {2: 2854, 3: 2016.7, 4: 1777, 5: 1709, 6: 1319}
# jobs: trials at once; by default one per two cores
# output: runs/experiments/seed_table4 (the default)

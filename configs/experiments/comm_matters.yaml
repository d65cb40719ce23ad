# Where communication matters: three 30 x 30 m search-and-rescue world kinds x four radios x
# three seeds, 3 robots, the `seed` profile (camera mapping within 5 m, 0.5 m/s), so that the
# team needs many goals and meets rarely. Each radio's time is put over the connected one's in
# the same world and seed (the report's "time / first" column and variants.png).
#
# Radios (variants, crossed with the matrix; the first is the reference):
#   connected   every link up, always (comm.model connected)
#   los5        the seed's radio: 5 m range and line of sight
#   made_net50  MADE-Net's model on the same 5 m line of sight, each exchange succeeding with
#               probability 0.5 (a failure blocks the link for the dropout interval)
#   blackout    every link down for the whole run (a scenario blackout from t = 0)
# Seeds: the three starts, each with its own world seed (seed rule per_start): seed s runs
# from start s in world s, the same (world, start) for every radio.
#
#   usar-swarm experiment configs/experiments/comm_matters.yaml --dry-run
#   usar-swarm experiment configs/experiments/comm_matters.yaml --only world=scatter,start=bottom_left
#   usar-swarm experiment configs/experiments/comm_matters.yaml                # all 36; resumable
#   usar-swarm experiment configs/experiments/comm_matters.yaml --report-only
name: comm_matters
description: building, rubble and scatter worlds x connected / 5 m LOS / MADE-Net 50 % / blackout
worlds:
  building: {config: ../building_30x30.yaml, time_limit_s: 1800}
  rubble: {config: ../rubble_30x30.yaml, time_limit_s: 1800}
  scatter: {config: ../world_30x30.yaml, time_limit_s: 1800}
robots: [3]
starts: [bottom_left, top_right, middle]
profiles:
  seed: {}
coverage_target: 0.95
seed:
  base: 1
  rule: per_start
overrides:
  run.mode: lockstep     # the same seed gives the same trial, however loaded the machine is
  agent.behaviour: explore
variants:
  connected: {comm.model: connected}
  los5: {comm.model: disk_los, comm.range_m: 5.0}
  made_net50: {comm.model: made_net, comm.range_m: 5.0, comm.made_net.success_prob: 0.5}
  blackout:
    comm.model: disk_los
    comm.range_m: 5.0
    scenario.events: [{kind: blackout, t_start_s: 0.0}]

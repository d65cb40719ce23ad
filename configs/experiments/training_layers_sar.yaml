# training_layers in the search-and-rescue worlds, where exploring takes many minutes rather
# than seconds: building and rubble, 30 x 30 m, 3 robots x 3 starts (a world seed per start),
# the training profile and the seed's 5 m line-of-sight radio. The navigator takes its grid
# every 0.5 s on its own (per_tick) or at each frontier search (on_plan). Each trial stops at
# 450 s of sim (a building trial takes 900 s and more to 95 %): the report's coverage
# milestones (50, 80, 90 %) and the coverage reached compare the two.
#
#   usar-swarm experiment configs/experiments/training_layers_sar.yaml --dry-run
#   usar-swarm experiment configs/experiments/training_layers_sar.yaml         # all 12; resumable
#   usar-swarm experiment configs/experiments/training_layers_sar.yaml --report-only
extends: comm_matters.yaml
name: training_layers_sar
description: training profile in building and rubble, nav grid per 0.5 s vs at each search
worlds:
  building: {time_limit_s: 450}
  rubble: {time_limit_s: 450}
  scatter: null
profiles:
  seed: null
  training: {}
overrides:
  comm.model: disk_los
  comm.range_m: 5.0
variants:
  connected: null
  los5: null
  made_net50: null
  blackout: null
  per_tick: {agent.explore.nav_grid_on_plan: false, agent.nav.grid_period_s: 0.5}
  on_plan: {agent.explore.nav_grid_on_plan: true, agent.nav.grid_period_s: 1.0}

# training_layers on the full profile: seed_table4's full rows (20 and 30 m), 2..6 robots x 3
# starts, the navigator's grid every 0.5 s (per_tick) or at each frontier search (on_plan).
extends: seed_table4.yaml
name: training_layers_full
description: full profile, nav grid per 0.5 s vs at each frontier search (20/30 m rows)
worlds:
  40: null
  60: null
profiles:
  training: null
  full: {}
reference:
  times_s:
    40: null
    60: null
variants:
  per_tick: {agent.explore.nav_grid_on_plan: false, agent.nav.grid_period_s: 0.5}
  on_plan: {agent.explore.nav_grid_on_plan: true, agent.nav.grid_period_s: 1.0}

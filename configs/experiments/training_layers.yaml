# The training profile's navigator taking its grid at each frontier search (one update of the
# map's derived layers for both) against taking it every 0.5 s on its own: seed_table4's
# training rows at 20 and 30 m, 2..6 robots x 3 starts, each trial once per variant, the
# same world and start for both. The report's "time / first" column is on_plan over per_tick.
#
#   usar-swarm experiment configs/experiments/training_layers.yaml --dry-run
#   usar-swarm experiment configs/experiments/training_layers.yaml            # all 60; resumable
#   usar-swarm experiment configs/experiments/training_layers.yaml --report-only
extends: seed_table4.yaml
name: training_layers
description: training profile, nav grid per 0.5 s vs at each frontier search (20/30 m rows)
worlds:
  40: null
  60: null
profiles:
  training: {}
  full: null
variants:
  per_tick: {agent.explore.nav_grid_on_plan: false, agent.nav.grid_period_s: 0.5}
  on_plan: {agent.explore.nav_grid_on_plan: true, agent.nav.grid_period_s: 1.0}
reference:
  times_s:
    40: null
    60: null

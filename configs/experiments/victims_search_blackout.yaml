# victims_search.yaml with the radio down for the whole run: every robot searches alone and
# a victim counts as found when one robot knows it. Its report sets each cell beside the
# connected runs' (the `baseline`).
#
#   usar-swarm experiment configs/experiments/victims_search_blackout.yaml
extends: victims_search.yaml
name: victims_search_blackout
description: time to find 8 victims in building worlds, teams of 2-6, whole-run blackout
baseline: victims_search.yaml
overrides:
  scenario.events: [{kind: blackout, t_start_s: 0.0}]

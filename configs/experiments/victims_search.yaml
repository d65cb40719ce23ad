# Search and rescue in earthquake-struck office floors: how long a team of 2-6 robots takes to
# find every victim (world.victims: 8 people lying in rooms, sitting at walls, half hidden
# beside debris), with the radio connected (disk + line of sight, 10 m through doorways). Its
# twin victims_search_blackout.yaml runs the same trials with every link down for the whole
# run; the report puts the two side by side, cell by cell.
#
# A trial ends when the team has found all 8 (run.until_victims) or at the time limit; each
# trial's summary.json holds the victims' figures (victims.time_to_find_all_s, found,
# localization errors, false detections) beside the coverage the report tabulates.
#
#   usar-swarm experiment configs/experiments/victims_search.yaml --dry-run
#   usar-swarm experiment configs/experiments/victims_search.yaml --only world=30,robots=3
#   usar-swarm experiment configs/experiments/victims_search.yaml
#   usar-swarm experiment configs/experiments/victims_search_blackout.yaml
name: victims_search
description: time to find 8 victims in building worlds, teams of 2-6, radio connected
worlds:
  30: {config: ../building_30x30.yaml, time_limit_s: 900}
  60: {config: ../building_60x40.yaml, time_limit_s: 2400}
robots: [2, 3, 4, 6]
starts: [bottom_left, middle]
profiles:
  training: {}
coverage_target: 0.95
seed:
  base: 1
  rule: same_world  # one floor per size: team sizes and radios search the same victims
overrides:
  run.mode: lockstep
  run.until_victims: 8
  run.stop_when_done: true  # a team that explored everything reachable stops searching
  world.victims.count: 8
  agent.behaviour: explore

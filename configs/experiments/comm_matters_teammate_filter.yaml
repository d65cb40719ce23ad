# comm_matters' building row again with teammates left out of the map where the radio places
# them (agent.mapping.teammate_filter_m 0.6: the Jackal's 0.33 m radius, a margin, and the
# team's 0.5 m/s times the beacon's age). In comm_matters a robot maps a teammate that drives
# past a doorway as an obstacle, as the seed's RTAB-Map did; from inside a room with a 5 m map
# range it may not see the doorway again for minutes, while the team map offers it goals
# beyond. Blackout is left out: without the radio there are no beacons and its trials are
# comm_matters' own.
#
#   usar-swarm experiment configs/experiments/comm_matters_teammate_filter.yaml --dry-run
#   usar-swarm experiment configs/experiments/comm_matters_teammate_filter.yaml    # 9; resumable
#   usar-swarm experiment configs/experiments/comm_matters_teammate_filter.yaml --report-only
extends: comm_matters.yaml
name: comm_matters_teammate_filter
description: comm_matters' building row, teammates placed by the radio left out of the map
worlds:
  rubble: null
  scatter: null
overrides:
  agent.mapping.teammate_filter_m: 0.6
variants:
  blackout: null

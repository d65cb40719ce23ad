# A scenario file (`scenario.file` in a run config, or `--set scenario.file=...`): the team is
# split into {r1} and the rest from 3 s to 8 s, then every radio is silent from 10 s to 12 s.
events:
  - kind: partition
    t_start_s: 3.0
    t_end_s: 8.0
    groups: [[r1]]
  - kind: blackout
    t_start_s: 10.0
    t_end_s: 12.0

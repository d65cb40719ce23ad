# The seed's matrix (Table 4, Figure 21) on the `seed` profile: the grid built from the ZED2
# depth camera alone within RTAB-Map's 5 m Grid/RangeMax, the Jackal's standard navigation
# limits (0.5 m/s, 1.57 rad/s), the 5 m line-of-sight radio; see
# usar_swarm/assets/profiles/seed.yaml for where each number comes from. The worlds, starts,
# seeds, time limits and reference times are seed_table4's; only the profile differs.
#
#   usar-swarm experiment configs/experiments/seed_table4_seed_profile.yaml --dry-run
#   usar-swarm experiment configs/experiments/seed_table4_seed_profile.yaml --only world=20 --only world=30
#   usar-swarm experiment configs/experiments/seed_table4_seed_profile.yaml        # all 60; resumable
#   usar-swarm experiment configs/experiments/seed_table4_seed_profile.yaml --report-only
extends: seed_table4.yaml
name: seed_table4_seed_profile
description: the seed's 60 trials (Table 4) on the seed profile (camera mapping, Jackal nav limits)
profiles:
  seed: {}
  training: null
  full: null

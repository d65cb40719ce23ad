# The seed's matrix under poor communication: MADE-Net's comm model, each exchange succeeding
# with probability 0.5 (a failure blocks the link for the dropout interval), on top of the same
# 5 m range. Its report puts each cell beside seed_table4's (the `baseline`), so what losing half
# the exchanges costs is read off cell by cell. It runs the seed's 60 trials on the training
# profile; the full-profile rows of seed_table4 check the profile, not the radio, so they are
# dropped here (null removes a key of the parent file).
#
#   usar-swarm experiment configs/experiments/seed_table4.yaml            # the baseline first
#   usar-swarm experiment configs/experiments/seed_table4_made_net.yaml
extends: seed_table4.yaml
name: seed_table4_made_net
description: the seed's 60 trials with MADE-Net comm loss (success probability 0.5)
baseline: seed_table4.yaml
profiles:
  full: null
overrides:
  comm.model: made_net
  comm.made_net.success_prob: 0.5

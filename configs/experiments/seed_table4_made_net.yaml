# The seed's matrix under poor communication: MADE-Net's comm model, each exchange succeeding
# with probability 0.5 (a failure blocks the link for the dropout interval), on top of the same
# 5 m range. Compare its report with seed_table4's to see what losing half the exchanges costs.
#
#   usar-swarm experiment configs/experiments/seed_table4_made_net.yaml
extends: seed_table4.yaml
name: seed_table4_made_net
description: the seed's 60 trials with MADE-Net comm loss (success probability 0.5)
overrides:
  comm.model: made_net
  comm.made_net.success_prob: 0.5

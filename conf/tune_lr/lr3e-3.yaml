# @package _global_
# A learning rate past the tuning grid's edge, 3e-3 for the actor and the critics together: the edge check of the
# MLP agents (docs/results/cpu-quick/tuning/README.md), whose grid winners sit at 1e-3.
agent:
  actor_lr: 3.0e-03
  critic_lr: 3.0e-03

# @package _global_
# The tuning study's learning rate 1e-3, for the actor and the critics together (conf/study/tuning.yaml).
agent:
  actor_lr: 1.0e-03
  critic_lr: 1.0e-03

# Sensitivity row: HypeRL-TD3 with the reference code's learning rates (actor 1e-6, critic 5e-5).
defaults:
  - hyperl
  - _self_
name: hyperl_ref_lr
actor_lr: 1.0e-6
critic_lr: 5.0e-5

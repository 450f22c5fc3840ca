# Sensitivity row: TD3 (MLP 2 x 256, MSE) with hyperl's learning rates (actor 1e-4, critic 3e-4).
defaults:
  - td3
  - _self_
name: td3_hyperl_lr
actor_lr: 1.0e-4
critic_lr: 3.0e-4

# TD3 (Huber): MLP 2 x 256 on z = [observation, params], Huber critic loss.
name: td3_huber
arch: mlp
use_params: true
hidden: [256, 256]
loss_function: smooth_l1
actor_lr: 3.0e-4
critic_lr: 3.0e-4
gamma: 0.99
tau: 0.005
policy_delay: 2
exploration_sigma: 0.1
policy_noise: 0.2
noise_clip: 0.5
deactivate_vmap: true

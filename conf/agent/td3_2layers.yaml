# TD3 (2 layers): one hidden layer of 256, as the HypeRL main nets, on z = [observation, params], MSE critic loss.
name: td3_2layers
arch: mlp
use_params: true
hidden: [256]
loss_function: l2
actor_lr: 3.0e-4
critic_lr: 3.0e-4
gamma: 0.99
tau: 0.005
policy_delay: 2
exploration_sigma: 0.1
policy_noise: 0.2
noise_clip: 0.5
deactivate_vmap: true

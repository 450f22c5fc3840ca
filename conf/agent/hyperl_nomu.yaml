# HypeRL-TD3 without mu: hyperl's hypernetwork actor and twin critics, with z = the observation alone (no params):
# the ablation that separates the hypernetwork architecture from knowing mu (beside td3_nomu).
name: hyperl_nomu
arch: hyper
use_params: false
hidden: [256]
embedding: [256, 512, 1024]
blocks_per_stage: 2
loss_function: smooth_l1
actor_lr: 1.0e-4
critic_lr: 3.0e-4
gamma: 0.99
tau: 0.005
policy_delay: 2
exploration_sigma: 0.1
policy_noise: 0.2
noise_clip: 0.5
deactivate_vmap: true

# HypeRL-TD3: actor and twin critics are gated two-layer main nets (hidden 256) whose weights come,
# per sample, from hypernetworks of z = [observation, params] (Sarafian et al. 2021), Huber critic loss.
name: hyperl
arch: hyper
use_params: true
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

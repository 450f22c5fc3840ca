# HypeRL-SAC: hyperl's hypernetworks on SAC. The actor's main net (hidden 256) outputs 2 x action_dim,
# split into loc and scale of a TanhNormal policy; twin HyperCritics; TorchRL's SACLoss with automatic
# entropy tuning (target entropy -dim(action)) and the Huber critic loss; hyperl's learning rates.
# The actor and log(alpha) step with every critic step (policy_delay 1); evaluation acts by tanh(loc).
name: hyperl_sac
algorithm: sac
arch: hyper
use_params: true
hidden: [256]
embedding: [256, 512, 1024]
blocks_per_stage: 2
loss_function: smooth_l1
actor_lr: 1.0e-4
critic_lr: 3.0e-4
alpha_lr: 3.0e-4
alpha_init: 1.0
gamma: 0.99
tau: 0.005
policy_delay: 1
deactivate_vmap: true

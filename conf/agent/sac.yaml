# SAC (Haarnoja et al. 2018): TanhNormal policy and twin critics, MLPs 2 x 256 on z = [observation, params],
# MSE critic loss, automatic entropy tuning (target entropy -dim(action)), every learning rate 3e-4.
# The actor and log(alpha) step with every critic step (policy_delay 1); evaluation acts by tanh(loc).
name: sac
algorithm: sac
arch: mlp
use_params: true
hidden: [256, 256]
loss_function: l2
actor_lr: 3.0e-4
critic_lr: 3.0e-4
alpha_lr: 3.0e-4
alpha_init: 1.0
gamma: 0.99
tau: 0.005
policy_delay: 1
deactivate_vmap: true

# SHAC (Xu et al., ICLR 2022) through the system's differentiable transition (hyperrl/shac.py): a deterministic
# tanh MLP actor of [observation, params], rolled window steps from rollout_envs episodes at once; an MLP
# state-value critic fit to TD(lambda) targets with a soft-updated target net; the actor's gradient norm clipped.
name: shac
algorithm: shac
arch: mlp
use_params: true
hidden: [256, 256]
actor_lr: 1.0e-3
critic_lr: 1.0e-3
gamma: 0.99
tau: 0.2
policy_delay: 1
window: 16
rollout_envs: 64
lmbda: 0.95
value_arch: mlp
critic_iterations: 16
critic_minibatches: 4
grad_clip: 1.0

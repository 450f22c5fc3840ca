# SHAC (Xu et al., ICLR 2022) through the system's differentiable transition (hyperrl/agents/shac.py): a deterministic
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
# the share of the old target value net kept at each update, SHAC's target_critic_alpha
# (target <- 0.2 target + 0.8 critic). agent.tau is the TD3/SAC rate: a shac agent refuses one
target_keep: 0.2
policy_delay: 1
window: null  # steps differentiated through per actor step; null = the system's default: KS 128, gyre 16
rollout_envs: 64
lmbda: 0.95
value_arch: mlp
critic_iterations: 16
critic_minibatches: 4
grad_clip: 1.0

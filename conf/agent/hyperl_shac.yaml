# HypeRL-SHAC: hyperl's hypernetwork actor of z = [observation, params] (main net hidden 256), learned
# through the differentiable transition as conf/agent/shac.yaml; value_arch picks the critic.
name: hyperl_shac
algorithm: shac
arch: hyper
use_params: true
hidden: [256]
embedding: [256, 512, 1024]
blocks_per_stage: 2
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

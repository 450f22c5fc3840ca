env:
  name: gyre_param
  system: gyre
  A_range:
  - 0.1
  - 0.4
  omega_range:
  - 0.6283185307179586
  - 3.141592653589793
  eps: 0.25
  start_range:
  - - 0.1
    - 1.9
  - - 0.1
    - 0.9
  target_range:
  - - 0.1
    - 1.9
  - - 0.1
    - 0.9
  dt: 0.1
  max_steps: 800
  speed: 0.2
  alpha: 0.1
  goal_tolerance: 0.005
  observe_phase: false
agent:
  name: sac
  arch: mlp
  use_params: true
  hidden:
  - 400
  - 300
  embedding:
  - 64
  - 64
  - 64
  blocks_per_stage: 2
  loss_function: l2
  actor_lr: 0.001
  critic_lr: 0.001
  gamma: 0.99
  tau: 0.005
  policy_delay: 1
  exploration_sigma: 0.1
  policy_noise: 0.2
  noise_clip: 0.5
  deactivate_vmap: true
  algorithm: sac
  alpha_init: 1.0
  alpha_lr: 0.0003
  window: 16
  rollout_envs: 64
  lmbda: 0.95
  value_arch: mlp
  critic_iterations: 16
  critic_minibatches: 4
  grad_clip: 1.0
  target_keep: 0.2
  stochastic_actor: false
  beta_decay: 0.5
  teacher_horizon: null
  teacher_iterations: null
  teacher_replan_every: null
protocol:
  name: quick
  total_episodes: 1920
  warmup_episodes: 10
  eval_every: 160
  eval_episodes: 100
  n_envs: 10
  batch_size: 128
  updates_per_episode: 50
  buffer_size: 200000
  checkpoint_every: 1
  max_steps: null
  budget: episodes
seed: 2
device: auto
torch_threads: 1
precision: fp32
params_source: 'true'
init_actor: null
resume: auto
overwrite: false
logger:
  progress: false
  wandb:
    mode: disabled
    project: hyperrl
collector:
  reset_at_each_iter: true

env:
  name: ks_param
  system: ks
  nu_range:
  - -0.25
  - 0.25
  y_ref_range:
  - -3.0
  - 3.0
  n_sensors: 8
  n_actuators: 8
  length: 22.0
  n_points: 64
  dt: 0.1
  actuator_width: 0.8
  frame_skip: 2
  max_steps: 1000
  burn_in: 100.0
  alpha: 0.1
  init_amplitude: 0.1
agent:
  name: shac
  arch: mlp
  use_params: true
  hidden:
  - 256
  - 256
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
  algorithm: shac
  alpha_init: 1.0
  alpha_lr: 0.0003
  window: 128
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
  total_episodes: 768
  warmup_episodes: 10
  eval_every: 128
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
init_actor: docs/results/cpu-quick/optimum/dagger/runs/ks_param/dagger/seed2
resume: auto
overwrite: false
logger:
  progress: false
  wandb:
    mode: disabled
    project: hyperrl
collector:
  reset_at_each_iter: false

# @package _global_
# Seconds: plumbing check for tests. Short episodes, tiny networks.
protocol:
  name: smoke
  total_episodes: 6
  warmup_episodes: 2
  eval_every: 4
  eval_episodes: 2
  n_envs: 2
  batch_size: 16
  updates_per_episode: 3
  buffer_size: 10000
  checkpoint_every: 1
  max_steps: 12
agent:
  embedding: [16, 16, 16]
  # SHAC's rows (read by shac agents only): 2 episodes at a time, as n_envs, so that the 6 episodes take 3
  # windows (3 actor steps) instead of ending together in the first window of 64 rows.
  rollout_envs: 2
  # DAgger's teacher (read by dagger agents only): the system's MPC with 2 refinements instead of its 4 (gyre) or
  # 15 (KS), so that the labels of a smoke run take seconds.
  teacher_iterations: 2

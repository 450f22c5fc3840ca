# @package _global_
# The paper's protocol (section 4): 2000 episodes, the first 100 with uniform random actions,
# 10 deterministic evaluation episodes every 200; reference code: batch 256, 100 updates per episode,
# replay buffer 1e6. n_envs = 1 collects one episode at a time, as Algorithm 2 does.
protocol:
  name: paper
  total_episodes: 2000
  warmup_episodes: 100
  eval_every: 200
  eval_episodes: 10
  n_envs: 1
  batch_size: 256
  updates_per_episode: 100
  buffer_size: 1000000
  checkpoint_every: 10
  max_steps: null

# @package _global_
# Minutes on a 2-core CPU: fewer episodes, collected 10 at a time, and a narrower hypernetwork.
protocol:
  name: quick
  total_episodes: 200
  warmup_episodes: 10
  eval_every: 20
  eval_episodes: 100    # the same 100 episodes at every evaluation: 10 are too noisy to rank agents
  n_envs: 10
  batch_size: 128
  updates_per_episode: 50
  buffer_size: 200000
  checkpoint_every: 1
  max_steps: null
agent:
  embedding: [64, 64, 64]

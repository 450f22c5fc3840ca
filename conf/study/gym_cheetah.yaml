# @package _global_
# The gymnasium study's HalfCheetah part (pip install -e '.[mujoco]'): 4 agents x 5 seeds.
#   python train.py +study=gym_cheetah -m
# The budget: 100 episodes of 1,000 steps (100,000 frames) with 250 updates per episode, so the same
# 0.25 updates per frame as the quick protocol's 50 per 200-step episode, and an evaluation of the same
# 100 episodes every 25. About 3.5 CPU-hours for the 20 runs on one core (docs/results/cpu-quick/gym/README.md).
defaults:
  - gym
  - _self_

protocol:
  total_episodes: 100
  eval_every: 25
  updates_per_episode: 250

hydra:
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: cheetah_param
      agent: hyperl,td3,td3_nomu,hyperl_nomu

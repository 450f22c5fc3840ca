# @package _global_
# The gymnasium study's Hopper part (pip install -e '.[mujoco]'): 4 agents x 3 seeds.
#   python train.py +study=gym_hopper -m
# The budget is HalfCheetah's, 100,000 frames at 0.25 updates per frame, counted in frames: Hopper's episodes end
# when it falls, so 100 finished episodes would end a run inside its first collections. Each collection of
# 10 envs x 1,000 steps counts as 10 episodes, so the runs collect, update and evaluate on cheetah_param's schedule.
defaults:
  - gym
  - _self_

protocol:
  total_episodes: 100
  eval_every: 25
  updates_per_episode: 250
  budget: frames

hydra:
  sweeper:
    params:
      seed: 0,1,2
      env: hopper_param
      agent: td3,td3_nomu,hyperl,hyperl_nomu

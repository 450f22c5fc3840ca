# @package _global_
# The gymnasium study (docs/results/cpu-quick/gym/): contextual-RL tasks built by system: gym, quick protocol.
#   python train.py +study=gym -m                                   # pendulum_param: 5 agents x 5 seeds
#   python train.py +study=gym_cheetah -m                          # cheetah_param: 4 agents x 5 seeds
# Seeds vary slowest, so an interrupted study has every agent at the same number of seeds.
# Re-running skips finished runs (summary.json) and resumes interrupted ones (checkpoint.pt).
defaults:
  - override /protocol: quick
  - override /hydra/launcher: joblib
  - _self_

resume: auto
torch_threads: 1
logger:
  progress: false
  wandb:
    mode: disabled

hydra:
  sweep:
    dir: docs/results/cpu-quick/gym/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: pendulum_param
      agent: hyperl,td3,td3_nomu,sac,hyperl_sac
  launcher:
    n_jobs: 1
    verbose: 10

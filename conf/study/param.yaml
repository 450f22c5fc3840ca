# @package _global_
# CPU-scale study, parametric tasks: 2 tasks x 5 agents x 5 seeds on the quick protocol.
#   python train.py +study=param -m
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
    dir: docs/results/cpu-quick/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: gyre_param,ks_param
      agent: hyperl,td3,td3_huber,td3_2layers,td3_nomu
  launcher:
    n_jobs: 2
    verbose: 10

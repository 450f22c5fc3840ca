# @package _global_
# CPU-scale study, learning-rate sensitivity: td3 with hyperl's rates, hyperl with the reference code's, 3 seeds.
#   python train.py +study=sensitivity -m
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
      seed: 0,1,2
      env: gyre_param,ks_param
      agent: td3_hyperl_lr,hyperl_ref_lr
  launcher:
    n_jobs: 2
    verbose: 10

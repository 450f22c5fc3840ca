# @package _global_
# CPU-scale study, SAC rows of the parametric tasks: 2 tasks x 2 agents x 5 seeds on the quick protocol.
#   python train.py +study=sac -m
# The same protocol, evaluation episodes and run folders as conf/study/param.yaml, so one report covers both.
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
      agent: hyperl_sac,sac
  launcher:
    n_jobs: 2
    verbose: 10

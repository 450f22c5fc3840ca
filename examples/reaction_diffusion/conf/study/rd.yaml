# @package _global_
# The reaction-diffusion study: hyperl, td3 and td3_nomu, 3 seeds each, on the quick protocol.
#   PYTHONPATH=examples/reaction_diffusion python train.py --config-dir examples/reaction_diffusion/conf +study=rd -m
# Optional second group (SAC):  ... +study=rd agent=sac,hyperl_sac -m
# Seeds vary slowest, so an interrupted study has every agent at the same number of seeds.
# Re-running skips finished runs (summary.json) and resumes interrupted ones (checkpoint.pt).
defaults:
  - override /env: reaction_diffusion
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
    dir: docs/results/cpu-quick/reaction-diffusion/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:
      seed: 0,1,2
      agent: hyperl,td3,td3_nomu
  launcher:
    n_jobs: 1
    verbose: 10

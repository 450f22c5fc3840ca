# @package _global_
# SHAC fine-tuning the imitated policies (docs/results/cpu-quick/optimum/finetune/): hyperl_shac started from
# hyperl_dagger's actor.pt of the same seed (init_actor), at the SHAC study's budget and window, seeds 0-4:
#   python train.py +study=finetune env=gyre_param protocol.total_episodes=1920 protocol.eval_every=320 \
#       'init_actor=docs/results/cpu-quick/optimum/dagger/runs/${env.name}/hyperl_dagger/seed${seed}' -m
# (docs/results/cpu-quick/optimum/run.sh finetune gives each system's budget). Re-running skips finished runs
# and resumes interrupted ones.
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
    dir: docs/results/cpu-quick/optimum/finetune/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: gyre_param
      agent: hyperl_shac
  launcher:
    n_jobs: 1
    verbose: 10

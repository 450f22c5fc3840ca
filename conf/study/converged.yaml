# @package _global_
# Baselines run to convergence (docs/results/cpu-quick/optimum/): the RL agents at the SHAC study's frame budget,
# on the tuning study's settings, seeds 0-2, each run in <env>/<agent>/seed<N>. One multirun per task:
#   python train.py +study=converged env=ks_param agent=sac,hyperl_sac tune_lr=... -m   (run.sh gives each agent's)
# ks_param: 768 episodes (SHAC's 768 x 1000 frames), gyre_param: 1920 episodes (SHAC's 1920 x 800 frames), with an
# evaluation every 64 (KS) or 160 (gyre) episodes so that the curve shows where it levels off.
# Re-running skips finished runs (summary.json) and resumes interrupted ones (checkpoint.pt).
defaults:
  - /tune_lr: lr-own
  - /tune_width: w-own
  - override /protocol: quick
  - override /hydra/launcher: joblib
  - _self_

resume: auto
torch_threads: 1
collector:
  reset_at_each_iter: true  # as the 200-episode runs of the main and tuning studies, whose rows these extend
logger:
  progress: false
  wandb:
    mode: disabled

hydra:
  sweep:
    dir: docs/results/cpu-quick/optimum/converged/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:  # run.sh gives each task's env, agents, budget and tuned setting on the command line
      seed: 0,1,2
      env: ks_param
      agent: sac,hyperl_sac
  launcher:
    n_jobs: 1
    verbose: 10

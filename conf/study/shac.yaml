# @package _global_
# Learning through the physics (docs/results/cpu-quick/shac/): shac and hyperl_shac on the quick protocol's
# widths and evaluation, one multirun per system (docs/results/cpu-quick/shac/run.sh runs all three):
#   python train.py +study=shac env=gyre_param protocol.total_episodes=1920 protocol.eval_every=320 -m
#   python train.py +study=shac env=ks_param agent.window=128 protocol.total_episodes=768 protocol.eval_every=128 -m
#   PYTHONPATH=examples/reaction_diffusion python train.py --config-dir examples/reaction_diffusion/conf \
#       +study=shac env=reaction_diffusion seed=0,1,2 protocol.total_episodes=6400 protocol.eval_every=640 -m
# The windows are those the gradient-health measurement chose (gradient-health/README.md): 16 steps on the
# gyre and the example, 128 on KS. Re-running skips finished runs and resumes interrupted ones.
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
    dir: docs/results/cpu-quick/shac/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:  # run.sh gives each system's env, window and budget on the command line
      seed: 0,1,2,3,4
      env: gyre_param
      agent: shac,hyperl_shac
  launcher:
    n_jobs: 1
    verbose: 10

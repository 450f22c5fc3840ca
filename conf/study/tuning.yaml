# @package _global_
# The equal-budget tuning study: every agent gets the same learning-rate grid on the quick protocol, on tuning
# seeds 100-102 (the evaluation seeds 0-4 stay unseen), selected per agent by the IQM of the final evaluation.
# The grid, one multirun per agent family (docs/results/cpu-quick/tuning/run.sh runs both, then the selection):
#   python train.py +study=tuning env=gyre_param agent=hyperl,hyperl_sac \
#       tune_lr=lr1e-4,lr3e-4,lr1e-3,lr-own seed=100,101,102 -m
#   python train.py +study=tuning env=gyre_param agent=td3,sac \
#       tune_lr=lr1e-4,lr3e-4,lr1e-3 tune_width=w-own,w400-300 seed=100,101,102 -m
# tune_lr sets the actor's and the critics' learning rates together; `lr-own` keeps the agent yaml's pair
# (hyperl's 1e-4/3e-4; the MLP agents' pair is 3e-4/3e-4, which lr3e-4 already is). tune_width=w400-300 gives
# the MLP agents Stable-Baselines3's TD3 width. Each run has its own folder <env>/<agent>/<tune_lr>_<tune_width>/seed<N>;
# re-running skips finished runs (summary.json) and resumes interrupted ones (checkpoint.pt).
defaults:
  - /tune_lr: lr-own
  - /tune_width: w-own
  - override /protocol: quick
  - override /hydra/launcher: joblib
  - _self_

resume: auto
torch_threads: 1
collector:
  reset_at_each_iter: true  # as the committed runs of conf/study/param.yaml and sac.yaml, which predate the option
logger:
  progress: false
  wandb:
    mode: disabled

hydra:
  sweep:
    dir: docs/results/cpu-quick/tuning/runs
    subdir: ${env.name}/${agent.name}/${hydra:runtime.choices.tune_lr}_${hydra:runtime.choices.tune_width}/seed${seed}
  sweeper:
    params:  # the hypernetwork agents' grid; run.sh gives the MLP agents' on the command line
      env: gyre_param,ks_param
      agent: hyperl,hyperl_sac
      tune_lr: lr1e-4,lr3e-4,lr1e-3,lr-own
      seed: 100,101,102
  launcher:
    n_jobs: 1
    verbose: 10

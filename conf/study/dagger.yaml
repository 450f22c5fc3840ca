# @package _global_
# DAgger of the MPC (docs/results/cpu-quick/optimum/dagger/): dagger and hyperl_dagger, seeds 0-4 (gyre_param,
# ks_param) or 0-2 (the example, through its --config-dir), each run in <env>/<agent>/seed<N>:
#   python train.py +study=dagger env=gyre_param -m          (docs/results/cpu-quick/optimum/run.sh dagger)
# The quick protocol's 200 episodes, 10 per DAgger iteration (KS: 50, protocol.n_envs=50 in run.sh, since a KS plan
# call for 50 rows costs about twice one for 10), and 50 regression steps per episode; the teacher is
# the system's MPC on its own schedule (a plan every replan_every steps), its CPU-seconds in each summary.json.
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
    dir: docs/results/cpu-quick/optimum/dagger/runs
    subdir: ${env.name}/${agent.name}/seed${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: gyre_param
      agent: dagger,hyperl_dagger
  launcher:
    n_jobs: 1
    verbose: 10

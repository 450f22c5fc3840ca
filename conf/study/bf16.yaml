# @package _global_
# Equal learning in bfloat16: hyperl and hyperl_sac with precision=bf16 on the parametric tasks,
# 2 tasks x 2 agents x 5 seeds on the quick protocol, next to the committed float32 runs of conf/study/param.yaml
# and conf/study/sac.yaml: the same seeds, protocol, evaluation episodes and collection mode (those runs predate
# collector.reset_at_each_iter and reset every env at each iteration), in a study folder of their own,
# docs/results/cpu-quick/bf16/runs/<env>/<agent>_bf16/seed<k> (docs/results/cpu-quick/bf16/README.md), so that
# an unfinished study adds no rows to the main study's report.
#   python train.py +study=bf16 -m
# Seeds vary slowest; re-running skips finished runs (summary.json) and resumes interrupted ones (checkpoint.pt).
defaults:
  - override /protocol: quick
  - override /hydra/launcher: joblib
  - _self_

precision: bf16
resume: auto
torch_threads: 1
collector:
  reset_at_each_iter: true
logger:
  progress: false
  wandb:
    mode: disabled

hydra:
  sweep:
    dir: docs/results/cpu-quick/bf16/runs
    subdir: ${env.name}/${agent.name}_${precision}/seed${seed}
  sweeper:
    params:
      seed: 0,1,2,3,4
      env: gyre_param,ks_param
      agent: hyperl,hyperl_sac
  launcher:
    n_jobs: 1
    verbose: 10

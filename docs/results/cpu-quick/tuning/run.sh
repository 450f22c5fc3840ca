#!/usr/bin/env bash
# The equal-budget tuning study (conf/study/tuning.yaml): the grid on the tuning seeds, per task and agent family.
#   bash docs/results/cpu-quick/tuning/run.sh [ENV...]     (default: gyre_param ks_param, in that order)
# N_JOBS=2 runs two runs at once (one torch thread each). Resumable at run granularity: a finished run is
# skipped (summary.json), an interrupted one resumes from its checkpoint.pt.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
ENVS=${*:-gyre_param ks_param}
N_JOBS=${N_JOBS:-1}
export OMP_NUM_THREADS=1
for env in $ENVS; do
  python train.py +study=tuning env=$env agent=td3,sac tune_lr=lr1e-4,lr3e-4,lr1e-3 tune_width=w-own,w400-300 \
    seed=100,101,102 hydra.launcher.n_jobs=$N_JOBS -m
  python train.py +study=tuning env=$env agent=hyperl,hyperl_sac tune_lr=lr1e-4,lr3e-4,lr1e-3,lr-own \
    seed=100,101,102 hydra.launcher.n_jobs=$N_JOBS -m
done

#!/usr/bin/env bash
# The equal-budget tuning study (conf/study/tuning.yaml), in stages:
#   bash docs/results/cpu-quick/tuning/run.sh [grid|eval|summary ...]   (default: all three, in this order)
#   grid     every agent's grid on the tuning seeds 100-102, task by task (ENVS, default gyre_param ks_param)
#   eval     the chosen setting of each agent on the evaluation seeds 0-4, where the committed runs lack it
#   summary  grid.csv, grid.md, selection.csv and the sensitivity figures (summarize.py)
# N_JOBS=2 runs two runs at once (one torch thread each). Resumable at run granularity: a finished run is
# skipped (summary.json), an interrupted one resumes from its checkpoint.pt.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
HERE=docs/results/cpu-quick/tuning
ENVS=${ENVS:-gyre_param ks_param}
N_JOBS=${N_JOBS:-1}
STAGES=${*:-grid eval summary}
export OMP_NUM_THREADS=1
for stage in $STAGES; do
  case $stage in
    grid)
      for env in $ENVS; do
        python train.py +study=tuning env=$env agent=td3,sac tune_lr=lr1e-4,lr3e-4,lr1e-3 \
          tune_width=w-own,w400-300 seed=100,101,102 hydra.launcher.n_jobs=$N_JOBS -m
        python train.py +study=tuning env=$env hydra.launcher.n_jobs=$N_JOBS -m  # hyperl, hyperl_sac
      done ;;
    eval)
      python $HERE/summarize.py --commands | while read -r command; do
        $command hydra.launcher.n_jobs=$N_JOBS -m < /dev/null
      done ;;
    summary)
      python $HERE/summarize.py ;;
    *) echo "error: unknown stage $stage (grid, eval, summary)" >&2; exit 2 ;;
  esac
done

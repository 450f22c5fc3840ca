#!/usr/bin/env bash
# The equal-budget tuning study (conf/study/tuning.yaml), in stages:
#   bash docs/results/cpu-quick/tuning/run.sh [grid|eval|sb3|edge|summary ...]   (default: all five, in this order)
#   grid     every agent's grid on the tuning seeds 100-102, task by task (ENVS, default gyre_param ks_param)
#   eval     the chosen setting of each agent on the evaluation seeds 0-4, where the committed runs lack it
#   sb3      the Stable-Baselines3 peer rows (benchmarks/sb3_peer.py) on seeds 0-4: TD3 at the project's setting
#            and at SB3's defaults, SAC at the project's (= SB3's) setting; needs pip install -e '.[sb3]'
#   edge     past the grid's edge: td3 and sac at 3e-3 on the tuning seeds, into edge/runs (their winners sit
#            at the grid's largest rate, 1e-3), then seeds 0-4 of an agent's best 3e-3 setting where it wins
#   summary  grid.csv, grid.md, selection.csv, the sensitivity figures, tuned.md, tuned.csv and edge/edge.md
#            (summarize.py)
# N_JOBS=2 runs two runs at once (one torch thread each). Resumable at run granularity: a finished run is
# skipped (summary.json), an interrupted one resumes from its checkpoint.pt; an SB3 seed in sb3_peer.csv is skipped.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
HERE=docs/results/cpu-quick/tuning
ENVS=${ENVS:-gyre_param ks_param}
N_JOBS=${N_JOBS:-1}
STAGES=${*:-grid eval sb3 edge summary}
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
    sb3)
      for env in $ENVS; do
        for run in "td3 project" "td3 sb3" "sac project"; do
          set -- $run
          python benchmarks/sb3_peer.py --env $env --algo $1 --setting $2 --seeds 0 1 2 3 4 --out $HERE/sb3
        done
      done ;;
    edge)
      for env in $ENVS; do
        python train.py +study=tuning env=$env agent=td3,sac tune_lr=lr3e-3 tune_width=w-own,w400-300 \
          seed=100,101,102 hydra.sweep.dir=$HERE/edge/runs hydra.launcher.n_jobs=$N_JOBS -m
      done
      python $HERE/summarize.py --edge-commands | while read -r command; do
        $command hydra.launcher.n_jobs=$N_JOBS -m < /dev/null
      done ;;
    summary)
      python $HERE/summarize.py ;;
    *) echo "error: unknown stage $stage (grid, eval, sb3, edge, summary)" >&2; exit 2 ;;
  esac
done

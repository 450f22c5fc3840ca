#!/usr/bin/env bash
# The optimum study's training runs, in stages (resumable at run granularity, one torch thread a run):
#   bash docs/results/cpu-quick/optimum/run.sh [converged ...]
#   converged  sac (tuned: lr 1e-3) and hyperl_sac (its own rates) on ks_param for 768 episodes, and tuned sac
#              (lr 1e-3, 400-300) on gyre_param for 1920 episodes: SHAC's frame budgets, seeds 0-2
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
STAGES=${*:-converged}
for stage in $STAGES; do
  case $stage in
    converged)
      KS="env=ks_param protocol.total_episodes=768 protocol.eval_every=64"
      GYRE="env=gyre_param protocol.total_episodes=1920 protocol.eval_every=160"
      python train.py +study=converged $KS agent=sac tune_lr=lr1e-3 -m
      python train.py +study=converged $KS agent=hyperl_sac -m
      python train.py +study=converged $GYRE agent=sac tune_lr=lr1e-3 tune_width=w400-300 -m ;;
    *) echo "error: unknown stage $stage (converged)" >&2; exit 2 ;;
  esac
done

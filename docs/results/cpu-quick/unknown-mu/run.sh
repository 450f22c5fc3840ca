#!/usr/bin/env bash
# Issue 19 study: the committed policies of gyre_param and ks_param under true, nominal, noisy, sysid and learned mu.
# Resumable per run: robustness keeps robustness.partial.jsonl and skips the (run, source) pairs already done.
set -euo pipefail
OUT=docs/results/cpu-quick/unknown-mu
RUNS=docs/results/cpu-quick/runs
EPISODES=${EPISODES:-64}
for env in gyre_param ks_param; do
  [ -f $OUT/$env/estimator_w20/estimator.pt ] || \
    python -m hyperrl.estimation fit --env $env --window 20 --out $OUT/$env/estimator_w20 --episodes 512 --epochs 30
  python -m hyperrl.estimation accuracy --env $env --windows 5 10 20 40 --out $OUT/$env \
    --learned $OUT/$env/estimator_w20/estimator.pt --episodes 256
  agents=""
  for a in hyperl hyperl_sac td3 td3_huber td3_2layers sac td3_nomu; do agents="$agents $RUNS/$env/$a"; done
  python -m hyperrl.estimation robustness $agents --out $OUT/$env --episodes $EPISODES \
    --sources nominal sysid learned:$OUT/$env/estimator_w20/estimator.pt --window 20 --every 20
done

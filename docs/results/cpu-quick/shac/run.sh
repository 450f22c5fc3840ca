#!/usr/bin/env bash
# The SHAC study: shac and hyperl_shac, 5 seeds on gyre_param and ks_param, 3 on the reaction-diffusion example.
# One run at a time, one torch thread; re-running skips finished runs and resumes interrupted ones.
#   bash docs/results/cpu-quick/shac/run.sh
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
python train.py +study=shac env=gyre_param protocol.total_episodes=1920 protocol.eval_every=320 -m
python train.py +study=shac env=ks_param protocol.total_episodes=768 protocol.eval_every=128 -m
PYTHONPATH=examples/reaction_diffusion python train.py --config-dir examples/reaction_diffusion/conf \
    +study=shac env=reaction_diffusion seed=0,1,2 protocol.total_episodes=6400 protocol.eval_every=640 -m

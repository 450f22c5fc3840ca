#!/usr/bin/env bash
# The SHAC study: shac and hyperl_shac, 5 seeds on gyre_param and ks_param, 3 on the reaction-diffusion example.
# One run at a time, one torch thread; re-running skips finished runs and resumes interrupted ones.
#   bash docs/results/cpu-quick/shac/run.sh [study|rerun|stochastic ...]   (default: study)
#   study       runs/: the study's rows, made with the target net keeping 0.8 of itself (agent.target_keep=0.8).
#               Those runs record the rate under its old key (agent.tau: 0.2), so over them resume=auto refuses
#               in one line; the stage reproduces them into an empty runs/.
#   rerun       rerun/runs/: the same at SHAC's target rate, target_keep 0.2 (the default)
#   stochastic  stochastic/runs/: gyre_param at target_keep 0.2 with a stochastic actor (agent.stochastic_actor=true)
# python docs/results/cpu-quick/shac/variants.py compares the variants with the study.
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
HERE=docs/results/cpu-quick/shac
GYRE="env=gyre_param protocol.total_episodes=1920 protocol.eval_every=320"
KS="env=ks_param protocol.total_episodes=768 protocol.eval_every=128"
EXAMPLE="env=reaction_diffusion seed=0,1,2 protocol.total_episodes=6400 protocol.eval_every=640"
every_system() {  # the three systems' multiruns, with the extra overrides "$@"
  python train.py +study=shac $GYRE "$@" -m
  python train.py +study=shac $KS "$@" -m
  PYTHONPATH=examples/reaction_diffusion python train.py --config-dir examples/reaction_diffusion/conf \
    +study=shac $EXAMPLE "$@" -m
}
for stage in ${*:-study}; do
  case $stage in
    study) every_system agent.target_keep=0.8 ;;
    rerun) every_system hydra.sweep.dir=$HERE/rerun/runs ;;
    stochastic) python train.py +study=shac $GYRE agent.stochastic_actor=true hydra.sweep.dir=$HERE/stochastic/runs -m ;;
    *) echo "error: unknown stage $stage (study, rerun, stochastic)" >&2; exit 2 ;;
  esac
done

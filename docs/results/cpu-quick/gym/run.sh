#!/usr/bin/env bash
# The gymnasium study (conf/study/gym.yaml, gym_cheetah.yaml), in stages:
#   bash docs/results/cpu-quick/gym/run.sh [train|train-1upf|report|maps ...]   (default: train report maps)
#   train   pendulum_param: hyperl, td3, td3_nomu, sac, hyperl_sac x seeds 0-4; cheetah_param (pip install -e
#           '.[mujoco]'): hyperl, td3, td3_nomu, hyperl_nomu x seeds 0-4; hopper_param: the same four x seeds 0-2.
#           Resumable at run granularity.
#   train-1upf  cheetah_param at 1 update per frame (conf/study/gym_cheetah_1upf.yaml): the same four x seeds 0-4,
#           in runs-1upf/
#   report  hyperrl.report's tables (P(hyperl > agent) with rliable intervals) and curves, per task
#   maps    hyperrl.evaluate's generalization maps over both parameters, inside and outside the training range
set -euo pipefail
cd "$(dirname "$0")/../../../.."
HERE=docs/results/cpu-quick/gym
STAGES=${*:-train report maps}
export OMP_NUM_THREADS=1
for stage in $STAGES; do
  case $stage in
    train)
      python train.py +study=gym -m
      python train.py +study=gym_cheetah -m
      python train.py +study=gym_hopper -m ;;
    train-1upf)
      python train.py +study=gym_cheetah_1upf -m ;;
    report)
      for env in pendulum_param cheetah_param hopper_param; do
        [ -d $HERE/runs/$env ] || continue
        python -m hyperrl.report $HERE/runs/$env --out $HERE/report/$env
      done
      if [ -d $HERE/runs-1upf/cheetah_param ]; then
        python -m hyperrl.report $HERE/runs-1upf/cheetah_param --out $HERE/report/cheetah_param_1upf
      fi ;;
    maps)
      # m and l from 0.25 to 3 times their defaults (training: 0.5 to 2); torso mass 0.25-3, friction 0.25-2
      python -m hyperrl.evaluate $HERE/runs/pendulum_param --out $HERE/maps/pendulum_param --cells 7 \
        --episodes-per-cell 16 --axis-1 0.25 3.0 --axis-2 0.25 3.0 --no-rollouts
      python -m hyperrl.evaluate $HERE/runs/cheetah_param --out $HERE/maps/cheetah_param --cells 5 \
        --episodes-per-cell 8 --axis-1 0.25 3.0 --axis-2 0.25 2.0 --no-rollouts
      # torso mass 0.25-3, foot friction 0.5-2.5 (training: 0.5-2 and 0.5-1.5); below 0.5 the foot's 2.0 scaled
      # falls under the floor's 1.0, which MuJoCo then takes: nothing would change there
      if [ -d $HERE/runs/hopper_param ]; then
        python -m hyperrl.evaluate $HERE/runs/hopper_param --out $HERE/maps/hopper_param --cells 5 \
          --episodes-per-cell 8 --axis-1 0.25 3.0 --axis-2 0.5 2.5 --no-rollouts
      fi ;;
    *) echo "error: unknown stage $stage (train, train-1upf, report, maps)" >&2; exit 2 ;;
  esac
done

#!/usr/bin/env bash
# The optimum study's training runs, in stages (resumable at run granularity, one torch thread a run):
#   bash docs/results/cpu-quick/optimum/run.sh [converged|dagger|finetune|diagnose ...]
#   converged  sac (tuned: lr 1e-3) and hyperl_sac (its own rates) on ks_param for 768 episodes, and tuned sac
#              (lr 1e-3, 400-300) on gyre_param for 1920 episodes: SHAC's frame budgets, seeds 0-2
#   dagger     dagger and hyperl_dagger (conf/study/dagger.yaml): gyre_param and ks_param seeds 0-4, the example 0-2;
#              on KS 50 episodes a DAgger iteration (4 iterations): a KS plan call for 50 rows costs about twice
#              one for 10 (dagger/plan_cost.py), so a label costs 2.5 times less
#   finetune   hyperl_shac started from hyperl_dagger's actor of the same seed (conf/study/finetune.yaml), at the SHAC
#              study's budgets and windows: gyre_param 1920 episodes, ks_param 768, seeds 0-4; on KS also shac
#              from dagger's
#   diagnose   the gyre's reach rates, cost split, failure classes and worst trajectories (diagnose.py: diagnosis/)
set -euo pipefail
cd "$(dirname "$0")/../../../.."
export OMP_NUM_THREADS=1 MKL_NUM_THREADS=1
STAGES=${*:-converged dagger finetune diagnose}
for stage in $STAGES; do
  case $stage in
    converged)
      KS="env=ks_param protocol.total_episodes=768 protocol.eval_every=64"
      GYRE="env=gyre_param protocol.total_episodes=1920 protocol.eval_every=160"
      python train.py +study=converged $KS agent=sac tune_lr=lr1e-3 -m
      python train.py +study=converged $KS agent=hyperl_sac -m
      python train.py +study=converged $GYRE agent=sac tune_lr=lr1e-3 tune_width=w400-300 -m ;;
    dagger)
      python train.py +study=dagger env=gyre_param -m
      python train.py +study=dagger env=ks_param protocol.n_envs=50 protocol.eval_every=50 -m
      PYTHONPATH=examples/reaction_diffusion python train.py --config-dir examples/reaction_diffusion/conf \
        +study=dagger env=reaction_diffusion seed=0,1,2 -m ;;
    finetune)
      FROM='init_actor=docs/results/cpu-quick/optimum/dagger/runs/${env.name}/hyperl_dagger/seed${seed}'
      python train.py +study=finetune env=gyre_param protocol.total_episodes=1920 protocol.eval_every=320 "$FROM" -m
      python train.py +study=finetune env=ks_param protocol.total_episodes=768 protocol.eval_every=128 "$FROM" -m
      python train.py +study=finetune env=ks_param protocol.total_episodes=768 protocol.eval_every=128 agent=shac \
        "${FROM/hyperl_dagger/dagger}" -m ;;
    diagnose)
      python docs/results/cpu-quick/optimum/diagnose.py ;;
    *) echo "error: unknown stage $stage (converged, dagger, finetune, diagnose)" >&2; exit 2 ;;
  esac
done

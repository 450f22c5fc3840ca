#!/usr/bin/env bash
# Issue 19 study: the committed policies under true, nominal, noisy, sysid and learned mu, and two-stage training.
#   bash docs/results/cpu-quick/unknown-mu/run.sh [STAGE...] with ENVS="gyre_param ks_param" (the default)
# As run for the committed study: the defaults for gyre_param; for ks_param (KS's 4D-Var costs 2.3 s an estimate)
#   ENVS=ks_param WINDOWS="5 10 20" ACC_EPISODES=128 bash .../run.sh estimator accuracy
#   ENVS=ks_param SEEDS="0 1 2" EVERY=200 SOURCES="nominal learned" bash .../run.sh robustness
# and KS sysid for hyperl and td3_2layers at seed 0 alone (its README). Two-stage training ran on gyre_param only.
# Stages (all by default, in this order):
#   estimator   fit the learned estimator (window 20; half the episodes act by a committed seed-0 MLP policy:
#               td3 on the gyre, sac on KS, whose td3 seed 0 diverged)
#   accuracy    estimation error against window length, in and out of the training range
#   two-stage   train hyperl seeds 0-2 with params_source=noisy:0.2 and with learned:<the estimator>
#   robustness  every committed run with an actor.pt, and the two-stage runs, under each source of mu
# Every stage is resumable: fit and accuracy are skipped when their file exists, training runs resume
# (resume=auto), robustness keeps robustness_returns.jsonl and measures only the (run, source) pairs it lacks.
set -euo pipefail
OUT=docs/results/cpu-quick/unknown-mu
RUNS=docs/results/cpu-quick/runs
EPISODES=${EPISODES:-64}
ENVS=${ENVS:-"gyre_param ks_param"}
SEEDS=${SEEDS:-}  # robustness: these seeds of each agent only ("0 1 2"); empty: every seed with an actor.pt
EVERY=${EVERY:-100}  # robustness: steps between two estimates of sysid and learned
SOURCES=${SOURCES:-"nominal sysid learned"}  # robustness: the sources beside true and the noisy grid
WINDOWS=${WINDOWS:-"5 10 20 40"}  # accuracy: the window lengths
ACC_EPISODES=${ACC_EPISODES:-256}  # accuracy: held-out windows, one per episode
STAGES=${*:-estimator accuracy two-stage robustness}
export OMP_NUM_THREADS=1

for env in $ENVS; do
  estimator=$OUT/$env/estimator_w20/estimator.pt
  for stage in $STAGES; do
    case $stage in
      estimator)
        [ -f "$estimator" ] || python -m hyperrl.estimation fit --env $env --window 20 --out $(dirname $estimator) \
          --policy $RUNS/$env/$([ $env = ks_param ] && echo sac || echo td3)/seed0 ;;
      accuracy)
        [ -f $OUT/$env/accuracy_$env.csv ] || python -m hyperrl.estimation accuracy --env $env \
          --windows $WINDOWS --out $OUT/$env --learned $estimator --episodes $ACC_EPISODES ;;
      two-stage)
        for source in noisy:0.2 learned:$estimator; do
          label=$(python -c "import sys; k, _, v = sys.argv[1].partition(':'); print(k + (v if k == 'noisy' else ''))" $source)
          python train.py env=$env agent=hyperl seed=0,1,2 params_source=$source resume=auto torch_threads=1 \
            collector.reset_at_each_iter=true logger.progress=false logger.wandb.mode=disabled hydra/launcher=joblib \
            hydra.launcher.n_jobs=1 hydra.sweep.dir=$OUT/runs "hydra.sweep.subdir=$env/hyperl_$label/seed\${seed}" -m
        done ;;
      robustness)
        runs=""
        for a in hyperl hyperl_sac td3 td3_huber td3_2layers sac td3_nomu; do
          if [ -z "$SEEDS" ]; then runs="$runs $RUNS/$env/$a"; continue; fi
          for k in $SEEDS; do
            if [ -f $RUNS/$env/$a/seed$k/actor.pt ]; then runs="$runs $RUNS/$env/$a/seed$k"; fi
          done
        done
        if [ -d $OUT/runs/$env ]; then runs="$runs $OUT/runs/$env"; fi
        python -m hyperrl.estimation robustness $runs --out $OUT/$env --episodes $EPISODES \
          --sources ${SOURCES/learned/learned:$estimator} --window 20 --every $EVERY ;;
      *) echo "error: unknown stage $stage" >&2; exit 2 ;;
    esac
  done
done

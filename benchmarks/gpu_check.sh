#!/usr/bin/env bash
# The GPU check, ready to run on one GPU in under 8 minutes:
#   1. the tests marked `cuda` (tests/test_cuda.py: envs, agents, a smoke run and its resume on the device);
#   2. benchmarks/envs.py, benchmarks/updates.py and its --precision comparison on the device;
#   3. a 20-episode slice of protocol=paper (5 warm-up episodes) for hyperl, td3 and hyperl in bf16 on ks_param
#      and gyre_param (the six slices run side by side), then benchmarks/paper_projection.py: frames/s,
#      updates/s and the projected wall time of the full paper protocol (4 tasks x 5 agents x 5 seeds).
#
#   benchmarks/gpu_check.sh                      # on cuda
#   benchmarks/gpu_check.sh --device cpu --tiny  # the same steps, tiny, on CPU (< 2 min on an idle 2-core CPU)
#   benchmarks/gpu_check.sh --out DIR            # keep logs and slices in DIR (default: a fresh temporary folder)
# Each step has a timeout; GPU_CHECK_TIMEOUT_SCALE (default 1) multiplies them on a loaded machine.
set -euo pipefail
cd "$(dirname "$0")/.."

device=cuda
tiny=0
out=""
while [[ $# -gt 0 ]]; do
  case "$1" in
    --device)
      [[ $# -ge 2 ]] || { echo "error: gpu_check.sh: --device needs a value (cuda, cuda:N or cpu)" >&2; exit 2; }
      device="$2"; shift 2 ;;
    --tiny) tiny=1; shift ;;
    --out)
      [[ $# -ge 2 ]] || { echo "error: gpu_check.sh: --out needs a folder" >&2; exit 2; }
      out="$2"; shift 2 ;;
    *) echo "error: gpu_check.sh: unknown argument '$1' (use --device cuda|cpu, --tiny, --out DIR)" >&2; exit 2 ;;
  esac
done
if [[ ! "$device" =~ ^(cpu|cuda(:[0-9]+)?)$ ]]; then
  echo "error: gpu_check.sh: --device must be cpu, cuda or cuda:N, got '$device'" >&2; exit 2
fi
if [[ "$device" == cuda* ]] && ! python -c "import sys, torch; sys.exit(0 if torch.cuda.is_available() else 1)"; then
  echo "error: gpu_check.sh: --device $device but torch sees no CUDA device (use --device cpu --tiny)" >&2; exit 2
fi
if [[ -n "$out" && -e "$out" && -n "$(ls -A "$out" 2>/dev/null)" ]]; then
  echo "error: gpu_check.sh: --out $out exists and is not empty" >&2; exit 2
fi
out="${out:-$(mktemp -d -t gpu_check.XXXXXX)}"
mkdir -p "$out"
trap 'echo "error: gpu_check.sh: the step at line $LINENO failed (logs in $out)" >&2' ERR
scale="${GPU_CHECK_TIMEOUT_SCALE:-1}"
if [[ ! "$scale" =~ ^[0-9]+$ || "$scale" -lt 1 ]]; then
  echo "error: gpu_check.sh: GPU_CHECK_TIMEOUT_SCALE must be a positive integer, got '$scale'" >&2; exit 2
fi
start=$SECONDS
stamp() { echo "[gpu_check $(( SECONDS - start )) s] $*"; }
stamp "device $device, tiny $tiny, logs in $out"
python -c "import torch; print('torch', torch.__version__, '|', torch.cuda.get_device_name() if torch.cuda.is_available() else 'no CUDA device')"

# ---- 1. tests marked cuda (on the chosen device)
stamp "tests marked cuda"
HYPERRL_TEST_DEVICE="$device" timeout $(( 300 * scale )) python -m pytest -q -m cuda tests/test_cuda.py 2>&1 | tail -n 3

# ---- 2. benchmarks
if [[ $tiny == 1 ]]; then
  env_args=(--quick --batch-sizes 1 256)
  update_args=(--quick --seconds 0.1 --repeats 2 --no-settings --no-check --systems ks)
else
  env_args=(--batch-sizes 1 256 4096 --repeats 3)
  update_args=(--no-settings --repeats 3)
fi
stamp "benchmarks/envs.py"
timeout $(( 240 * scale )) python benchmarks/envs.py --device "$device" "${env_args[@]}" >"$out/envs.log" 2>&1
grep -E "^\| (ks|gyre) |^speedup_vs_reference" "$out/envs.log"
stamp "benchmarks/updates.py"
timeout $(( 240 * scale )) python benchmarks/updates.py --device "$device" --agents hyperl td3 "${update_args[@]}" >"$out/updates.log" 2>&1
grep -E "^\| (hyperl|td3) \| (ks|gyre) \| [0-9]|ratio_vs_plain_torch:" "$out/updates.log"
stamp "benchmarks/updates.py --precision"
timeout $(( 300 * scale )) python benchmarks/updates.py --device "$device" --agents hyperl td3 --precision \
  "${update_args[@]}" >"$out/precision.log" 2>&1
grep -E "^\| (hyperl|td3) \| (ks|gyre) \| (paper|quick|default) |bf16_speedup_hyperl:" "$out/precision.log"

# ---- 3. slices of the paper protocol
common=(protocol=paper "device=$device" logger.wandb.mode=disabled logger.progress=false)
if [[ $tiny == 1 ]]; then
  common+=(protocol.total_episodes=4 protocol.warmup_episodes=2 protocol.eval_every=2 protocol.eval_episodes=2
           protocol.max_steps=20 protocol.updates_per_episode=2 protocol.batch_size=16)
else
  common+=(protocol.total_episodes=20 protocol.warmup_episodes=5 protocol.eval_every=10)
fi
stamp "20-episode slices of protocol=paper (tiny: 4 episodes of 20 steps)"
pids=()
# hyperl also in bf16 (hyperrl.nets.precision): the mode every GPU user switches on first.
for env in ks_param gyre_param; do
  for agent in hyperl td3 hyperl:bf16; do
    precision="${agent#*:}"; [[ $precision == "$agent" ]] && precision=fp32
    agent="${agent%%:*}"
    extra=("precision=$precision")
    [[ $tiny == 1 && $agent == hyperl ]] && extra+=("agent.embedding=[16,16,16]")
    [[ $tiny == 1 && $env == ks_param ]] && extra+=(env.burn_in=1.0)
    dir="$out/slices/$env/${agent}_$precision"
    # On a GPU the four run side by side (16 cores; each slice is bound by kernel launches on its own core).
    timeout $(( 420 * scale )) python train.py "${common[@]}" "env=$env" "agent=$agent" "${extra[@]}" "hydra.run.dir=$dir" \
      >"$out/slice_${env}_${agent}_$precision.log" 2>&1 &
    if [[ $tiny == 1 ]]; then  # one at a time on a CPU
      wait $! || { echo "error: gpu_check.sh: slice $env/$agent failed (see $out)" >&2; exit 1; }
    else
      pids+=($!)
    fi
  done
done
for pid in "${pids[@]+"${pids[@]}"}"; do
  wait "$pid" || { echo "error: gpu_check.sh: a slice failed (logs in $out)" >&2; exit 1; }
done
stamp "projection"
python benchmarks/paper_projection.py "$out"/slices/*/* | tee "$out/projection.log"
if [[ $tiny == 1 ]]; then
  echo "(tiny mode: 20-step episodes and 2 updates per episode; the projection only shows that the path works)"
fi
stamp "done"

"""Environment throughput: batched ``KSEnv`` / ``GyreEnv`` against the one-at-a-time numpy reference scheme.

Measures env-steps per second (``steps x batch / seconds``) of ``hyperrl``'s TorchRL environments at
several batch sizes through ``env.step(td)`` (random actions in ``[-1, 1]``, the ``"next"`` tensordict
re-used as the next input), and of the numpy reference environments in ``benchmarks/reference_numpy.py``,
which step one environment at a time as the paper's code does: stepping ``B`` of them takes ``B``
times as long, so their env-steps/s is the same at every batch size (measured before and after the
batched rows of each system; the better of the two is used).

Only stepping is timed: construction, reset and burn-in (kept short with ``burn_in=1.0``) happen before
a warm-up, and each configuration is timed in ``--repeats`` windows of at least ``--min-time`` seconds
and ``--min-steps`` steps; the best window is reported (as ``timeit`` does: other processes only ever
slow a window down). On Linux the script also reports, per row, how much of the machine's CPU other
processes used meanwhile: on a shared 2-core machine a busy neighbour stalls torch's 2-thread
(OpenMP/MKL FFT) kernels by 10-100x, so numbers taken under load are not comparable (rerun when the
machine is idle; the default ``--threads 1`` only needs one free core).

    python benchmarks/envs.py                 # full run (~1 min on 2 CPU cores)
    python benchmarks/envs.py --quick         # smoke run (a few seconds)
    python benchmarks/envs.py --device cuda

The last lines are ``speedup_vs_reference: <x>``, the KS env-steps/s of ``KSEnv`` at batch 256 divided by
the numpy reference's KS env-steps/s, and ``speedup_vs_reference_batch1: <x>``, the same at batch 1.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from functools import partial
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent))

from reference_numpy import NumpyGyreEnv, NumpyKSEnv  # noqa: E402

from hyperrl.envs import GyreEnv, KSEnv  # noqa: E402
from hyperrl.envs.base import ParametricEnv  # noqa: E402

SYSTEMS = ("ks", "gyre")
SPEEDUP_BATCH = 256


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def _cpu_ticks() -> tuple[int, int] | None:
    """(busy, total) jiffies of all CPUs from ``/proc/stat``, or None where it is not available."""
    try:
        with open("/proc/stat") as f:
            fields = [int(x) for x in f.readline().split()[1:]]
    except (OSError, ValueError):
        return None
    idle = fields[3] + (fields[4] if len(fields) > 4 else 0)  # idle + iowait
    return sum(fields[:8]) - idle, sum(fields[:8])


class LoadMeter:
    """Fraction of the machine's CPU time that *other* processes used between :meth:`start` and :meth:`stop`."""

    def start(self) -> None:
        self._ticks, self._self_cpu = _cpu_ticks(), _self_cpu_seconds()

    def stop(self) -> float | None:
        end, self_cpu = _cpu_ticks(), _self_cpu_seconds()
        if self._ticks is None or end is None:
            return None
        busy, total = end[0] - self._ticks[0], end[1] - self._ticks[1]
        if total <= 0:
            return None
        hz = os.sysconf("SC_CLK_TCK")
        others = busy / hz - (self_cpu - self._self_cpu)
        return max(0.0, others / (total / hz))


def _self_cpu_seconds() -> float:
    t = os.times()
    return t.user + t.system


def _time_windows(
    run_chunk: Callable[[int], None],
    chunk: int,
    min_time: float,
    min_steps: int,
    repeats: int,
    sync: Callable[[], None],
) -> list[float]:
    """Steps/s of ``repeats`` windows; each window runs chunks of ``chunk`` steps until both minimums are met."""
    rates = []
    for _ in range(repeats):
        steps = 0
        sync()
        start = time.perf_counter()
        while True:
            run_chunk(chunk)
            steps += chunk
            sync()
            elapsed = time.perf_counter() - start
            if elapsed >= min_time and steps >= min_steps:
                break
        rates.append(steps / elapsed)
    return rates


def make_env(system: str, batch: int, device: torch.device, seed: int) -> ParametricEnv:
    """A ``KSEnv`` (``ks_param`` ranges, short burn-in) or ``GyreEnv`` (``gyre_param`` ranges) of ``batch`` envs."""
    if system == "ks":
        return KSEnv(nu_range=(-0.25, 0.25), batch_size=[batch], device=device, seed=seed, burn_in=1.0)
    return GyreEnv(
        A_range=(0.1, 0.4),
        omega_range=(2 * math.pi / 10, 2 * math.pi / 2),
        batch_size=[batch],
        device=device,
        seed=seed,
    )


def bench_hyperrl(system: str, batch: int, device: torch.device, args: argparse.Namespace) -> float:
    """Env-steps/s of the batched TorchRL env: the best window's ``steps * batch / seconds``."""
    env = make_env(system, batch, device, seed=args.seed)
    gen = torch.Generator(device=device).manual_seed(args.seed)
    action_shape = env.action_spec.shape
    state = {"td": env.reset()}

    def run_chunk(n: int) -> None:
        td = state["td"]
        for _ in range(n):
            td["action"] = torch.rand(action_shape, generator=gen, device=device) * 2 - 1
            td = env.step(td)["next"]
        state["td"] = td

    with torch.no_grad():
        _time_windows(run_chunk, args.chunk, args.warmup_time, args.warmup, 1, lambda: _sync(device))
        rates = _time_windows(run_chunk, args.chunk, args.min_time, args.min_steps, args.repeats, lambda: _sync(device))
        n_bad = int((~torch.isfinite(env.state.reshape(batch, -1)).all(dim=-1)).sum())
    if n_bad:
        print(f"  warning: {n_bad} of {batch} {system} envs hold a non-finite state", flush=True)
    return max(rates) * batch


def bench_reference(system: str, args: argparse.Namespace) -> float:
    """Env-steps/s of one numpy reference env (batch 1), best window."""
    if system == "ks":
        env = NumpyKSEnv(nu_range=(-0.25, 0.25), burn_in=1.0, seed=args.seed)
    else:
        env = NumpyGyreEnv(A_range=(0.1, 0.4), omega_range=(2 * math.pi / 10, 2 * math.pi / 2), seed=args.seed)
    rng = np.random.default_rng(args.seed)
    n_act = 8 if system == "ks" else 2
    env.reset()

    def run_chunk(n: int) -> None:
        for _ in range(n):
            env.step(rng.uniform(-1.0, 1.0, n_act))

    _time_windows(run_chunk, args.chunk, args.warmup_time, args.warmup, 1, lambda: None)
    rates = _time_windows(run_chunk, args.chunk, args.min_time, args.min_steps, args.repeats, lambda: None)
    return max(rates)


def _fmt(x: float) -> str:
    return f"{x:,.0f}"


def _measured(fn: Callable[[], float], meter: LoadMeter) -> tuple[float, str]:
    """``fn()`` and the other processes' CPU load while it ran, formatted."""
    meter.start()
    value = fn()
    return value, _fmt_load(meter.stop())


def _fmt_load(load: float | None) -> str:
    return "n/a" if load is None else f"{100 * load:.0f}%"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto", help="auto (cuda if available), cpu or cuda[:i]")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 256, 4096])
    parser.add_argument("--systems", nargs="+", choices=SYSTEMS, default=list(SYSTEMS))
    parser.add_argument("--min-time", type=float, default=0.5, help="seconds per timing window (at least)")
    parser.add_argument("--min-steps", type=int, default=20, help="steps per timing window (at least)")
    parser.add_argument("--repeats", type=int, default=5, help="timing windows per configuration (best is kept)")
    parser.add_argument("--warmup", type=int, default=10, help="untimed steps before timing (at least)")
    parser.add_argument("--warmup-time", type=float, default=0.3, help="untimed seconds before timing (at least)")
    parser.add_argument("--chunk", type=int, default=5, help="steps between clock reads")
    parser.add_argument(
        "--threads",
        type=int,
        default=1,
        help="torch.set_num_threads; 0 keeps torch's default (default 1, as train.py: a second intra-op thread "
        "gains nothing at batch <= 256 and stalls when another process shares the cores)",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="tiny run: batches 1, 16, 256; short windows")
    args = parser.parse_args(argv)
    if args.quick:
        args.batch_sizes = [b for b in args.batch_sizes if b <= SPEEDUP_BATCH] or [1]
        args.min_time, args.min_steps, args.repeats = 0.1, 5, 2
        args.warmup, args.warmup_time, args.chunk = 3, 0.05, 5
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_flush_denormal(True)
    if args.threads:
        torch.set_num_threads(args.threads)
    if args.device == "auto":
        device = torch.device("cuda" if torch.cuda.is_available() else "cpu")
    else:
        device = torch.device(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu"
    print(f"device: {device} ({name})")
    print(f"torch: {torch.__version__}, numpy: {np.__version__}, python: {platform.python_version()}")
    print(f"torch threads: {torch.get_num_threads()}, cpu cores: {os.cpu_count()}")
    print(
        f"timing: best of {args.repeats} windows of >= {args.min_time:g} s and >= {args.min_steps} steps, "
        f"after a warm-up of >= {args.warmup_time:g} s and >= {args.warmup} steps"
    )
    idle = LoadMeter()
    idle.start()
    time.sleep(0.5)
    before = idle.stop()
    if before is not None:
        print(f"CPU used by other processes before the run: {100 * before:.0f}% of {os.cpu_count()} cores")
    print()
    meter = LoadMeter()
    meter.start()

    reference: dict[str, float] = {}
    results: dict[tuple[str, int], float] = {}
    loads: dict[tuple[str, int], str] = {}
    row_meter = LoadMeter()
    for system in args.systems:
        ref_before, load_before = _measured(partial(bench_reference, system, args), row_meter)
        print(
            f"[{system}] numpy reference (batch 1): {_fmt(ref_before)} env-steps/s"
            f" (other processes' CPU: {load_before})",
            flush=True,
        )
        for batch in args.batch_sizes:
            row_meter.start()
            results[system, batch] = bench_hyperrl(system, batch, device, args)
            loads[system, batch] = _fmt_load(row_meter.stop())
            print(
                f"[{system}] hyperrl batch {batch}: {_fmt(results[system, batch])} env-steps/s"
                f" (other processes' CPU: {loads[system, batch]})",
                flush=True,
            )
        ref_after, load_after = _measured(partial(bench_reference, system, args), row_meter)
        print(
            f"[{system}] numpy reference again (batch 1): {_fmt(ref_after)} env-steps/s"
            f" (other processes' CPU: {load_after})",
            flush=True,
        )
        # The best of the two reference runs: noise only ever lowers a rate.
        reference[system], loads[system, 0] = max((ref_before, load_before), (ref_after, load_after))

    during = meter.stop()
    print()
    if during is not None:
        print(f"CPU used by other processes during the run: {100 * during:.0f}% of {os.cpu_count()} cores")
        if during > 0.1:
            hint = "rerun when idle" if torch.get_num_threads() == 1 else "rerun when idle, or with --threads 1"
            print(f"warning: the machine was busy; these numbers are not comparable ({hint})")
    print()
    print(
        "| system | batch | hyperrl env-steps/s | numpy reference env-steps/s | speedup "
        "| other CPU load (hyperrl / reference) |"
    )
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for system in args.systems:
        for batch in args.batch_sizes:
            ours, ref = results[system, batch], reference[system]
            load = f"{loads[system, batch]} / {loads[system, 0]}"
            print(f"| {system} | {batch} | {_fmt(ours)} | {_fmt(ref)} | {ours / ref:.1f}x | {load} |")
    print()
    if "ks" in args.systems and SPEEDUP_BATCH in args.batch_sizes:
        print(f"speedup_vs_reference: {results['ks', SPEEDUP_BATCH] / reference['ks']:.1f}")
    else:
        print("speedup_vs_reference: n/a (needs --systems ks and batch 256)")
    if "ks" in args.systems and 1 in args.batch_sizes:
        print(f"speedup_vs_reference_batch1: {results['ks', 1] / reference['ks']:.2f}")
    else:
        print("speedup_vs_reference_batch1: n/a (needs --systems ks and batch 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

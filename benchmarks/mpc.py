"""Return against planning compute for ``hyperrl.control.mpc``: how its defaults were chosen.

On one fixed set of instances of ``gyre_param`` or ``ks_param`` (``make_env(conf, batch_size=N, seed=S)``),
every configuration below is run as a full MPC episode through the real env; the table gives the
planning-model steps per instance and re-planning (a backward pass counts as two), the planning wall time
per control step for the batch of N (CPU seconds of the process: robust to other processes on a shared machine),
and the mean return. A ladder doubles the compute of the default
(``x0.5`` ... ``x4``): where a doubling no longer buys more than a few percent, the planner has converged.

    python benchmarks/mpc.py --env gyre_param --instances 16            # ~10 min on a busy 2-core CPU
    python benchmarks/mpc.py --env ks_param --instances 4
    python benchmarks/mpc.py --env gyre_param --only default x2 --instances 32   # seconds per step at 32

Timings are wall times on a shared machine: compare rows of one run, not across machines or runs.
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
import time
from dataclasses import asdict, replace
from pathlib import Path

import torch

from hyperrl.control import CRUDE_MPC, DEFAULT_MPC, PlannerSettings, mpc, open_loop, replay, start_state
from hyperrl.envs import make_env
from hyperrl.envs.rollouts import rollout_returns

ENVS = {
    "gyre_param": {
        "name": "gyre_param",
        "system": "gyre",
        "A_range": [0.1, 0.4],
        "omega_range": [2 * math.pi / 10, 2 * math.pi / 2],
        "eps": 0.25,
        "max_steps": 800,
        "alpha": 0.1,
    },
    "ks_param": {
        "name": "ks_param",
        "system": "ks",
        "nu_range": [-0.25, 0.25],
        "y_ref_range": [-3.0, 3.0],
        "n_sensors": 8,
        "burn_in": 100.0,
        "max_steps": 1000,
        "frame_skip": 2,
        "alpha": 0.1,
    },
}


def _configs(system: str) -> dict[str, PlannerSettings | str]:
    """Named configurations: ``PlannerSettings``, or ``"open_loop"`` / ``"zero"`` for the references."""
    base = DEFAULT_MPC[system]
    configs: dict[str, PlannerSettings | str] = {"zero": "zero", "crude gradient": CRUDE_MPC[system]}
    if system == "gyre":
        configs["open_loop"] = "open_loop"
        configs["gradient polish (3 Adam steps on 4 best)"] = replace(base, gradient_steps=3, refine=4)
        configs["no pursuit candidate"] = replace(base, pursuit=False)
        configs["no cost-to-go"] = replace(base, terminal_weight=0.0)
        configs["no restarts (explore=0)"] = replace(base, explore=0.0)
        configs["horizon 80"] = replace(base, horizon=80)
        configs["horizon 250"] = replace(base, horizon=250)
        configs["x0.25 (256 candidates)"] = replace(base, candidates=base.candidates // 4)
        configs["x0.5 (512 candidates)"] = replace(base, candidates=base.candidates // 2)
        configs["default"] = base
        configs["x2 (2048 candidates)"] = replace(base, candidates=2 * base.candidates)
        configs["x2 (8 iterations)"] = replace(base, iterations=2 * base.iterations)
    else:
        configs["horizon 10"] = replace(base, horizon=10)
        configs["horizon 20"] = replace(base, horizon=20)
        configs["truncated gradient, 10-step windows"] = replace(base, gradient_window=10)
        configs["lr 0.1"] = replace(base, lr=0.1)
        configs["x0.5 (8 iterations)"] = replace(base, iterations=8)
        configs["default"] = base
        configs["x2 (30 iterations)"] = replace(base, iterations=2 * base.iterations)
        configs["x2 (horizon 80)"] = replace(base, horizon=2 * base.horizon)
    return configs


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--env", choices=sorted(ENVS), default="gyre_param")
    parser.add_argument("--instances", type=int, default=16)
    parser.add_argument("--seed", type=int, default=12345)
    parser.add_argument("--max-steps", type=int, default=None, help="shorter episodes (KS: most cost is early)")
    parser.add_argument("--only", nargs="*", default=None, help="names of the configurations to run")
    parser.add_argument("--open-loop-iterations", type=int, default=150)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--csv", type=Path, default=None, help="also write the table as CSV")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)
    env_cfg = ENVS[args.env]
    env = make_env(env_cfg, batch_size=args.instances, seed=args.seed, max_steps=args.max_steps)
    instances = start_state(env, env.reset())
    configs = _configs(env_cfg["system"])
    if args.only:
        unknown = set(args.only) - set(configs)
        if unknown:
            parser.error(f"unknown configurations {sorted(unknown)}; known: {list(configs)}")
        configs = {k: v for k, v in configs.items() if k in args.only}
    rows = []
    print(
        f"{args.env}: {args.instances} instances (seed {args.seed}), {env.max_steps} steps, "
        f"{torch.get_num_threads()} thread(s)"
    )
    print("| configuration | model steps / replan | CPU s per control step | return | episode length |")
    print("|---|---:|---:|---:|---:|")
    for name, settings in configs.items():
        td = env.reset(instances.clone())
        start = time.perf_counter()
        if settings == "zero":
            rollout, seconds, steps = (
                replay(env, td, torch.zeros(args.instances, env.max_steps, env.action_dim)),
                0.0,
                0,
            )
        elif settings == "open_loop":
            rollout, seconds = open_loop(env, td, iterations=args.open_loop_iterations, return_seconds=True)
            steps = 3 * args.open_loop_iterations * env.max_steps
        else:
            rollout, seconds = mpc(env, td, settings=settings, seed=args.seed, return_seconds=True)
            steps = settings.model_steps_per_replan()
        wall = time.perf_counter() - start
        stats = rollout_returns(rollout)
        active = max(int(stats["length"].max()), 1)
        row = {
            "configuration": name,
            "model_steps_per_replan": steps,
            "seconds_per_step": seconds / active,
            "return_mean": float(stats["return"].mean()),
            "length_mean": float(stats["length"].float().mean()),
            "wall_seconds": wall,
            "settings": asdict(settings) if isinstance(settings, PlannerSettings) else settings,
        }
        rows.append(row)
        print(
            f"| {name} | {steps:,} | {row['seconds_per_step']:.4f} | {row['return_mean']:.2f} | "
            f"{row['length_mean']:.0f} |",
            flush=True,
        )
    if args.csv:
        with open(args.csv, "w", newline="") as fh:
            writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
            writer.writeheader()
            writer.writerows(rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())

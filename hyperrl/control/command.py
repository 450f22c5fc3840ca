"""``python -m hyperrl.control RUN... --episodes N --out DIR``: how far from optimal is every trained agent?

Evaluates every finished policy found under the RUN paths (``actor.pt`` files, run folders, or folders
searched recursively), MPC, the open loop (gyre only, by default), zero control and uniform random actions
on the same N instances, and writes ``oc_gap.csv``, ``oc_episodes.csv``, ``oc_gap.md``, ``oc_gap.png`` and
``oc_gap.json`` into DIR (see :mod:`hyperrl.control.gap`). Bad input is one line ``error: …``, exit code 2,
before any work; so is a DIR that holds outputs of another command or of other inputs, unless ``--overwrite``
(:mod:`hyperrl.common.outputs`).

    python -m hyperrl.control docs/results/cpu-quick/runs/gyre_param --episodes 32 \\
        --out docs/results/cpu-quick/optimal-control/gyre_param
"""

from __future__ import annotations

import logging
import platform
import sys
import time
from collections.abc import Sequence
from dataclasses import asdict, replace
from pathlib import Path

import torch

from hyperrl.common.cli import OneLineArgumentParser, add_overwrite_option
from hyperrl.common.errors import ConfigError, fail, os_error
from hyperrl.common.outputs import Outputs, check_outputs
from hyperrl.common.run_folder import run_inputs
from hyperrl.control.core import default_mpc
from hyperrl.control.gap import compare, find_policy_runs
from hyperrl.control.models import planning_model_class
from hyperrl.control.tables import format_markdown, write_outputs
from hyperrl.envs import resolve_system

logger = logging.getLogger("hyperrl.control")
# The files write_outputs (hyperrl.control.tables) writes: the manifest's record of them.
OUTPUTS = Outputs(
    "python -m hyperrl.control", ("oc_gap.csv", "oc_episodes.csv", "oc_gap.md", "oc_gap.png", "oc_gap.json")
)


def _parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog="python -m hyperrl.control", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", metavar="RUN", help="run folders, their actor.pt files, or folders of runs")
    parser.add_argument("--episodes", type=int, default=32, help="instances, shared by every controller (32)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--seed", type=int, default=123_456, help="seed of the instances and of MPC's sampling")
    parser.add_argument("--max-steps", type=int, default=None, help="shorter episodes, for quick checks")
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1)")
    parser.add_argument("--include-unfinished", action="store_true", help="also runs without summary.json")
    parser.add_argument(
        "--open-loop",
        choices=("auto", "yes", "no"),
        default="auto",
        help="evaluate the full-episode open loop (auto: where the planning model says so: gyre, not KS)",
    )
    parser.add_argument("--open-loop-iterations", type=int, default=150)
    for name, kind in (
        ("horizon", int),
        ("iterations", int),
        ("replan-every", int),
        ("candidates", int),
        ("elites", int),
        ("gradient-steps", int),
        ("lr", float),
        ("terminal-weight", float),
    ):
        parser.add_argument(f"--mpc-{name}", type=kind, default=None, help=f"override the MPC default {name}")
    add_overwrite_option(parser)
    return parser


def _inputs(args) -> dict[str, object]:
    """What the outputs are made of: the RUN arguments (relative to ``--out``) and every argument that changes them."""
    return {
        "runs": run_inputs(args.runs, args.out),
        **{key: getattr(args, key) for key in ("episodes", "seed", "max_steps", "include_unfinished")},
        **{key: getattr(args, key) for key in ("open_loop", "open_loop_iterations")},
        **{key: value for key, value in vars(args).items() if key.startswith("mpc_")},
    }


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    try:
        if args.episodes < 1:
            raise ConfigError(f"--episodes must be >= 1, got {args.episodes}")
        if args.max_steps is not None and args.max_steps < 1:
            raise ConfigError(f"--max-steps must be >= 1, got {args.max_steps}")
        if args.threads < 1:
            raise ConfigError(f"--threads must be >= 1, got {args.threads}")
        if args.open_loop_iterations < 0:
            raise ConfigError(f"--open-loop-iterations must be >= 0, got {args.open_loop_iterations}")
        if args.out.exists() and not args.out.is_dir():
            raise ConfigError(f"--out {args.out} exists and is not a folder")
        runs = find_policy_runs(args.runs, include_unfinished=args.include_unfinished)
        check_outputs(args.out, OUTPUTS, _inputs(args), args.overwrite)
        env_cfg = runs[0].env_cfg
        system = str(env_cfg.get("system"))
        try:
            env_cls = resolve_system(system)
            model_cls = planning_model_class(env_cls)
        except ValueError as err:  # a system that does not import, has no transition, or a model that does not import
            raise ConfigError(str(err)) from None
        overrides = {
            key: getattr(args, f"mpc_{key}")
            for key in (
                "horizon",
                "iterations",
                "replan_every",
                "candidates",
                "elites",
                "gradient_steps",
                "lr",
                "terminal_weight",
            )
            if getattr(args, f"mpc_{key}") is not None
        }
        settings = replace(default_mpc(env_cls), **overrides)
        try:
            settings.validate()
        except ValueError as err:
            raise ConfigError(str(err)) from None
        if args.device != "cpu" and not (args.device.startswith("cuda") and torch.cuda.is_available()):
            raise ConfigError(f"--device {args.device} is not available here")
    except ConfigError as err:
        fail(str(err))

    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(args.threads)
    torch.set_flush_denormal(True)
    with_open_loop = args.open_loop == "yes" or (args.open_loop == "auto" and model_cls.open_loop_by_default)
    env_name = runs[0].env_name
    logger.info("%s: %d policies, %d instances, MPC %s", env_name, len(runs), args.episodes, settings)
    start, cpu_start = time.perf_counter(), time.process_time()
    results, env = compare(
        runs,
        episodes=args.episodes,
        seed=args.seed,
        mpc_settings=settings,
        open_loop_iterations=args.open_loop_iterations if with_open_loop else None,
        max_steps=args.max_steps,
        device=args.device,
    )
    seeds_present: dict[str, list] = {}
    for run in runs:
        seeds_present.setdefault(run.agent, []).append(run.seed)
    meta = {
        "env": env_name,
        "env_config": env_cfg,
        "episodes": args.episodes,
        "seed": args.seed,
        "max_steps": env.max_steps,
        "mpc": asdict(settings),
        "open_loop_iterations": args.open_loop_iterations if with_open_loop else None,
        "runs": [str(run.path) for run in runs],
        "seeds_present": seeds_present,
        "wall_seconds": time.perf_counter() - start,
        "cpu_seconds": time.process_time() - cpu_start,
        "threads": args.threads,
        "machine": f"{platform.machine()} {platform.processor() or ''} torch {torch.__version__}".strip(),
        "command": "python -m hyperrl.control " + " ".join(sys.argv[1:] if argv is None else argv),
    }
    try:
        rows = write_outputs(args.out, results, env, meta)  # all files or none (a staging folder)
    except OSError as err:
        fail(f"cannot write {err.filename or args.out}: {os_error(err)}")
    print(format_markdown(rows, meta))
    logger.info("wrote %s (%.0f s)", args.out, meta["wall_seconds"])
    return 0

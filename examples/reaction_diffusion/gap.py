"""Every trained agent's gap to the exact optimum (LQR), per (lam, c) cell, in and out of the training range.

    python examples/reaction_diffusion/gap.py RUN... --out DIR [--cells N] [--episodes-per-cell K] [--seed S]

RUN is a run folder or a folder of runs of :class:`~reaction_diffusion.ReactionDiffusionEnv`. On the map of
the class's ``map_axes`` (``N x N`` cells), every run, uniform random actions, the clipped LQR (``lqr.py``)
and MPC (:func:`hyperrl.control.mpc` with its defaults, planning through the env's transition) face the same
episodes per cell (:func:`hyperrl.evaluation.evaluate_grid`, one seed), and

- ``DIR/gap.csv``: one row per run and cell: ``agent, seed, lam, c, return_mean, random_return_mean,
  lqr_return_mean, bound_mean, gap, cost_ratio, lqr_saturated_episodes, in_training_range, run,
  mpc_return_mean, mpc_cost_ratio``, with ``gap = (R_agent - R_random) / (R_lqr - R_random)`` (1: as good
  as LQR, 0: no better than random), ``cost_ratio = R_agent / R_lqr`` (the agent's cost in units of the
  optimal cost, >= 1 up to saturation: random actions cost so much that the gap of any stabilising policy
  is close to 1) and ``mpc_cost_ratio = R_mpc / R_lqr``, MPC's own distance from the exact optimum (it
  respects the action bounds, so it may dip below 1 where the clipped LQR saturates);
- ``DIR/gap_summary.csv``: per agent, and for MPC, the mean over seeds and cells of ``gap`` and
  ``cost_ratio``, inside and outside the training range;
- ``DIR/gap_<agent>.png``: the map of the gap (mean over seeds) and of ``log10(cost_ratio)`` per agent.

``--no-mpc`` leaves MPC out (its columns empty). On the default 9 x 9 map with 16 episodes per cell, MPC
plans for all 1296 episodes at once.

Bad input is one line ``error: ...`` and exit code 2, before any work; so is a DIR that holds outputs of another
command or of other inputs, unless ``--overwrite`` (:mod:`hyperrl.common.outputs`).
"""

from __future__ import annotations

import json
import logging
import sys
import time
from collections import defaultdict
from dataclasses import asdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")

import numpy as np  # noqa: E402
import torch  # noqa: E402

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script: import the example beside it

from lqr import lqr_policy, optimal_cost  # noqa: E402
from reaction_diffusion import ReactionDiffusionEnv  # noqa: E402

from hyperrl.agents.policy import load_policy  # noqa: E402
from hyperrl.common.cli import OneLineArgumentParser, add_overwrite_option  # noqa: E402
from hyperrl.common.errors import ConfigError, fail  # noqa: E402
from hyperrl.common.files import save_figure, write_csv  # noqa: E402
from hyperrl.common.outputs import (  # noqa: E402
    Outputs,
    check_outputs,
    record_outputs,  # noqa: E402
)
from hyperrl.common.run_folder import find_runs, run_inputs  # noqa: E402
from hyperrl.control import mpc, mpc_settings  # noqa: E402
from hyperrl.envs import make_env, resolve_system  # noqa: E402
from hyperrl.envs.rollouts import rollout_returns  # noqa: E402
from hyperrl.evaluation.maps import evaluate_grid, grid_values, map_axes, map_episodes_per_cell  # noqa: E402
from hyperrl.evaluation.plots import map_grid_figure  # noqa: E402

log = logging.getLogger("gap")
COLUMNS = [
    "agent", "seed", "lam", "c", "return_mean", "random_return_mean", "lqr_return_mean", "bound_mean", "gap",
    "cost_ratio", "lqr_saturated_episodes", "in_training_range", "run", "mpc_return_mean", "mpc_cost_ratio",
]  # fmt: skip
OUTPUTS = Outputs("examples/reaction_diffusion/gap.py", ("gap.csv", "gap_summary.csv", "gap_*.png", "gap.json"))


def _parse(argv: list[str] | None):
    parser = OneLineArgumentParser(prog="examples/reaction_diffusion/gap.py", description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path, metavar="RUN")
    parser.add_argument("--out", type=Path, required=True)
    parser.add_argument("--cells", type=int, default=9, help="cells per axis (9)")
    parser.add_argument("--episodes-per-cell", type=int, default=None, help="the class's map_episodes_per_cell")
    parser.add_argument("--seed", type=int, default=0, help="seed of the shared episodes")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--no-mpc", dest="mpc", action="store_false", help="leave MPC out")
    add_overwrite_option(parser)
    args = parser.parse_args(argv)
    if args.cells < 1:
        raise ConfigError(f"--cells must be >= 1, got {args.cells}")
    if args.episodes_per_cell is not None and args.episodes_per_cell < 1:
        raise ConfigError(f"--episodes-per-cell must be >= 1, got {args.episodes_per_cell}")
    if args.out.exists() and not args.out.is_dir():
        raise ConfigError(f"--out {args.out} exists and is not a folder")
    inputs = {
        "runs": run_inputs(args.runs, args.out),
        **{k: getattr(args, k) for k in ("cells", "episodes_per_cell", "seed", "mpc")},
    }
    check_outputs(args.out, OUTPUTS, inputs, args.overwrite)
    return args


def _load_runs(paths: list[Path]) -> list[dict]:
    from omegaconf import OmegaConf

    runs = []
    for path in find_runs(paths):
        config = OmegaConf.to_container(OmegaConf.load(path / "config.yaml"), resolve=True)
        try:
            cls = resolve_system(config["env"]["system"])
        except ValueError as err:
            raise ConfigError(f"{path}: {err}") from None
        if not issubclass(cls, ReactionDiffusionEnv):
            raise ConfigError(f"{path} is a run of {cls.__name__}, not of ReactionDiffusionEnv")
        try:
            policy = load_policy(path)
        except (OSError, ValueError, RuntimeError, KeyError) as err:
            raise ConfigError(f"{path}: cannot load its policy ({err})") from None
        runs.append({"path": path, "env": config["env"], "agent": config["agent"]["name"], "seed": config["seed"],
                     "policy": policy})  # fmt: skip
    envs = {json.dumps(run["env"], sort_keys=True) for run in runs}
    if len(envs) > 1:
        raise ConfigError("the runs were trained on different env configurations; compare one at a time")
    return runs


def references(env_cfg: dict, grid: dict, episodes: int, seed: int, with_mpc: bool = True) -> dict[str, np.ndarray]:
    """Random actions, clipped LQR, MPC and the unconstrained bound per cell, on the episodes every run sees."""
    with torch.no_grad():
        out = _fixed_references(env_cfg, grid, episodes, seed)
    starts_env, starts = out.pop("starts")
    if with_mpc:  # MPC differentiates through the transition: outside no_grad
        start = time.process_time()
        rollout = mpc(starts_env, starts_env.reset(starts), seed=seed)
        returns = rollout_returns(rollout)["return"].double().reshape(*out["lqr"].shape, episodes)
        out["mpc"] = returns.mean(-1).numpy()
        log.info("mpc: %d episodes in %.0f CPU s", starts.numel(), time.process_time() - start)
    return out


def _fixed_references(env_cfg: dict, grid: dict, episodes: int, seed: int) -> dict:
    random = evaluate_grid(env_cfg, None, grid, episodes, seed=seed)
    env = make_env(env_cfg, batch_size=1, seed=0)
    policy = lqr_policy(env)
    lqr = evaluate_grid(env_cfg, policy, grid, episodes, seed=seed)
    saturated = (policy.module.saturated > 0).double().reshape(*lqr.batch_size, episodes).mean(-1)
    # The same starts evaluate_grid gave every controller: one env of that batch and seed, shared_starts.
    (name_1, v1), (name_2, v2) = grid.items()
    cells = len(v1) * len(v2)
    starts_env = make_env(env_cfg, batch_size=cells * episodes, seed=seed)
    mesh = torch.stack(torch.meshgrid(v1.double(), v2.double(), indexing="ij"), dim=-1).reshape(cells, 1, 2)
    params = torch.full((cells, episodes, 2), float("nan"), dtype=torch.float64)
    order = [starts_env.param_names.index(name_1), starts_env.param_names.index(name_2)]
    params[..., order] = mesh.expand(cells, episodes, 2)
    starts = starts_env.shared_starts(params).reshape(-1)
    bound = -optimal_cost(starts_env, starts["params"], starts["state"]).reshape(len(v1), len(v2), episodes)
    return {
        "random": random["return_mean"].numpy(),
        "lqr": lqr["return_mean"].numpy(),
        "bound": bound.mean(-1).numpy(),
        "saturated": saturated.numpy(),
        name_1: lqr[name_1].numpy(),
        name_2: lqr[name_2].numpy(),
        "starts": (starts_env, starts),
    }


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    try:
        args = _parse(argv)
        runs = _load_runs(args.runs)
    except ConfigError as err:
        fail(str(err))
    torch.set_num_threads(args.threads)
    env_cfg = runs[0]["env"]
    axes = map_axes(env_cfg)
    episodes = args.episodes_per_cell or map_episodes_per_cell(env_cfg)
    values = grid_values(axes, args.cells)
    grid = {a.name: v for a, v in zip(axes, values, strict=True)}
    ref = references(env_cfg, grid, episodes, args.seed, with_mpc=args.mpc)
    mpc_ratio = ref["mpc"] / ref["lqr"] if args.mpc else None
    env = make_env(env_cfg, batch_size=1, seed=0)
    box = [getattr(env, f"{a.name}_range") for a in axes]
    v1, v2 = ref[axes[0].name], ref[axes[1].name]
    inside = (v1 >= box[0][0] - 1e-9) & (v1 <= box[0][1] + 1e-9) & (v2 >= box[1][0] - 1e-9) & (v2 <= box[1][1] + 1e-9)
    rows, gaps, ratios = [], defaultdict(list), defaultdict(list)
    for run in runs:
        result = evaluate_grid(env_cfg, run["policy"], grid, episodes, seed=args.seed)["return_mean"].numpy()
        gap = (result - ref["random"]) / (ref["lqr"] - ref["random"])
        ratio = result / ref["lqr"]
        gaps[run["agent"]].append(gap)
        ratios[run["agent"]].append(ratio)
        log.info("%s seed %s: mean gap %.4f, mean cost ratio %.3f", run["agent"], run["seed"], gap.mean(), ratio.mean())
        for i, j in np.ndindex(*gap.shape):
            rows.append(
                [run["agent"], run["seed"], f"{v1[i, j]:.6g}", f"{v2[i, j]:.6g}", f"{result[i, j]:.6g}",
                 f"{ref['random'][i, j]:.6g}", f"{ref['lqr'][i, j]:.6g}", f"{ref['bound'][i, j]:.6g}",
                 f"{gap[i, j]:.6g}", f"{ratio[i, j]:.6g}", f"{ref['saturated'][i, j]:.4g}", bool(inside[i, j]),
                 str(run["path"]), f"{ref['mpc'][i, j]:.6g}" if args.mpc else "",
                 f"{mpc_ratio[i, j]:.6g}" if args.mpc else ""]
            )  # fmt: skip
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "gap.csv", COLUMNS, rows)
    summary = []
    for agent in gaps:
        gap, ratio = np.mean(gaps[agent], axis=0), np.mean(ratios[agent], axis=0)
        for where, mask in (("inside", inside), ("outside", ~inside)):
            if mask.any():
                summary.append([agent, len(gaps[agent]), where, f"{gap[mask].mean():.6g}", f"{ratio[mask].mean():.6g}"])
        maps = {f"{agent}: gap to LQR": gap, f"{agent}: log10 cost ratio": np.log10(np.maximum(ratio, 1e-12))}
        fig = map_grid_figure(
            maps, (axes[0].name, values[0].numpy()), (axes[1].name, values[1].numpy()), dict.fromkeys(maps, box),
            label="gap  /  log10 cost ratio", suptitle=f"{agent} ({len(gaps[agent])} seeds) vs the exact LQR optimum",
        )  # fmt: skip
        save_figure(fig, args.out / f"gap_{agent}.png")
    if args.mpc:
        mpc_gap = (ref["mpc"] - ref["random"]) / (ref["lqr"] - ref["random"])
        for where, mask in (("inside", inside), ("outside", ~inside)):
            if mask.any():
                summary.append(["mpc", "", where, f"{mpc_gap[mask].mean():.6g}", f"{mpc_ratio[mask].mean():.6g}"])
        log.info("mpc: mean gap %.4f, mean cost ratio %.4f", mpc_gap.mean(), mpc_ratio.mean())
    write_csv(args.out / "gap_summary.csv", ["agent", "seeds", "cells", "gap_mean", "cost_ratio_mean"], summary)
    settings = {
        "cells": args.cells,
        "episodes_per_cell": episodes,
        "seed": args.seed,
        "axes": [vars(a) for a in axes],
        "lqr_saturated_episodes_mean": float(ref["saturated"].mean()),
        "mpc": asdict(mpc_settings(make_env(env_cfg, batch_size=1, seed=0))) if args.mpc else None,
        "runs": [str(r["path"]) for r in runs],
    }
    (args.out / "gap.json").write_text(json.dumps(settings, indent=2))
    record_outputs(args.out, ["gap.csv", "gap_summary.csv", "gap.json", *(f"gap_{agent}.png" for agent in gaps)])
    log.info("wrote %s", args.out / "gap.csv")
    return 0


if __name__ == "__main__":
    sys.exit(main())

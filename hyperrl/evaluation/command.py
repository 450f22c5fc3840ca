"""Generalization maps (or curves) and rollout figures of trained policies.

    python -m hyperrl.evaluate RUN... --out DIR [--cells N] [--episodes-per-cell K] [--seed S] [--max-steps T]
        [--axes NAME [NAME]] [--params true|nominal|noisy:SIGMA|sysid|learned:PATH] [--window W] [--every K]
        [--overwrite]

RUN is a run folder (``actor.pt`` or ``checkpoint.pt`` beside ``config.yaml``) or a folder of runs, all of one
env. Writes ``DIR/generalization.csv`` (one row per run and grid cell), one heatmap per run (``maps/``), the
mean map over seeds of each agent, the difference maps ``hyperl - <agent>`` (and ``hyperl_sac - sac``), for a
system whose episodes end early (``terminates``: the gyre's goal) each cell's ``reach_rate`` and ``steps_to_reach``
in the CSV and the mean reach-rate maps (``reach_maps_<env>.png``), and
the paper's rollout figures (KS controlled solutions, or gyre trajectories over the FTLE field with their cost
curves). ``--params`` chooses what the policies see as mu (:mod:`hyperrl.estimation`; the dynamics always run
with the true mu): the true values (default), the nominal centre of the training range, the truth plus noise
of ``SIGMA`` range widths drawn once per episode, or an online estimate (system identification over the last
``--window`` steps, or a learned estimator file), re-estimated every ``--every`` steps; the CSV's
``params_source`` column records it.

The axes are the system class's ``map_axes``; ``--axes`` names one or two parameters instead. Over one (a system
with one parameter, or ``--axes NAME``) it is a curve: the CSV has one axis column, and
``generalization_<env>.png`` draws the return against the parameter per agent (mean over seeds, each seed thin,
the training range shaded, the differences beside). A folder that holds outputs of another command or of other
inputs is refused before any work unless ``--overwrite`` (:mod:`hyperrl.common.outputs`).
"""

from __future__ import annotations

import json
import logging
import time
from collections import Counter, defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")  # a command-line tool writes files; it never opens windows

import numpy as np  # noqa: E402
import torch  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from hyperrl.agents.policy import load_policy  # noqa: E402
from hyperrl.common.checks import check_seed  # noqa: E402
from hyperrl.common.cli import OneLineArgumentParser, add_overwrite_option  # noqa: E402
from hyperrl.common.errors import ConfigError, fail, os_error  # noqa: E402
from hyperrl.common.files import save_figure, write_csv  # noqa: E402
from hyperrl.common.outputs import (  # noqa: E402
    Outputs,
    check_outputs,
    input_path,
    staged_outputs,  # noqa: E402
)
from hyperrl.common.run_folder import CONFIG_FILE, REFERENCE_AGENT, find_runs, run_inputs  # noqa: E402
from hyperrl.envs import make_env, resolve_system  # noqa: E402
from hyperrl.envs.factory import env_keywords, import_object  # noqa: E402
from hyperrl.estimation import make_params_transform, parse_params_source  # noqa: E402
from hyperrl.evaluation.maps import GridAxis, evaluate_grid, grid_values, map_axes, map_episodes_per_cell  # noqa: E402
from hyperrl.evaluation.plots import generalization_curve_figure, map_grid_figure  # noqa: E402

__all__ = ["EvaluatedRun", "difference_maps", "main"]

log = logging.getLogger(__name__)
# Difference maps beyond "hyperl - <agent>": each hypernetwork agent against its MLP counterpart.
COUNTERPARTS = {"hyperl_sac": "sac"}
COLUMNS_AFTER_AXES = ["return_mean", "return_std", "episodes", "in_training_range"]
REACH_COLUMNS = ["reach_rate", "steps_to_reach"]  # last, and only for systems whose episodes end early
OUTPUTS = Outputs("python -m hyperrl.evaluate", ("generalization.csv", "evaluation.json", "*.png", "maps/*.png"))


@dataclass
class EvaluatedRun:
    """A run folder, its policy, and (after :func:`main` evaluates it) its grid."""

    path: Path
    env_cfg: dict[str, Any]
    agent: str
    seed: int
    policy: Any
    grid: Any = None

    @property
    def label(self) -> str:
        return f"{self.agent} seed{self.seed}"


def _load(path: Path) -> EvaluatedRun:
    if not (path / CONFIG_FILE).is_file():
        raise ConfigError(f"{path} holds no {CONFIG_FILE}: a map needs the run's env, agent and seed")
    config = OmegaConf.to_container(OmegaConf.load(path / CONFIG_FILE), resolve=True)
    try:
        policy = load_policy(path)
    except (OSError, ValueError, RuntimeError, KeyError) as err:
        raise ConfigError(f"{path}: cannot load its policy ({err})") from None
    return EvaluatedRun(path, dict(config["env"]), str(config["agent"]["name"]), int(config["seed"]), policy)


def _training_box(env_cfg: dict[str, Any], axes: tuple[GridAxis, ...]) -> tuple[tuple[float, float], ...]:
    """The training range of each axis: the yaml's ``<name>_range``, else the constructor's default.

    A system whose ranges live elsewhere in its yaml (``system: gym``: ``parameters.<name>.range``) is asked
    for the env's own ``<name>_range``.
    """
    keywords = env_keywords(resolve_system(env_cfg["system"]))
    if any(f"{a.name}_range" not in env_cfg and f"{a.name}_range" not in keywords for a in axes):
        env = make_env(env_cfg, batch_size=1, seed=0)
        return tuple(tuple(float(v) for v in getattr(env, f"{a.name}_range")) for a in axes)
    ranges = [env_cfg.get(f"{a.name}_range", keywords[f"{a.name}_range"].default) for a in axes]
    return tuple(tuple(float(v) for v in r) for r in ranges)


def _in_box(values: tuple[np.ndarray, ...], box) -> np.ndarray:
    tol = 1e-9
    inside = np.ones(np.shape(values[0]), dtype=bool)
    for v, (low, high) in zip(values, box, strict=True):  # one or two axes, every cell at once
        inside &= (v >= low - tol) & (v <= high + tol)
    return inside


def _parse(argv: list[str] | None):
    parser = OneLineArgumentParser(prog="python -m hyperrl.evaluate", description=__doc__.split("\n\n")[0])
    parser.add_argument("runs", nargs="+", type=Path, help="run folders, or folders of runs (one env)")
    parser.add_argument("--out", type=Path, required=True, help="output folder")
    parser.add_argument("--cells", type=int, default=9, help="cells per axis (default 9)")
    parser.add_argument("--episodes-per-cell", type=int, default=None, help="default: 32 for the gyre, 16 for KS")
    parser.add_argument("--seed", type=int, default=0, help="seed of the grid's starts and targets")
    parser.add_argument(
        "--axes", nargs="+", metavar="NAME", help="one parameter (a curve) or two (a map); default: its map_axes"
    )
    parser.add_argument("--axis-1", type=float, nargs=2, metavar=("LOW", "HIGH"), help="range of the first axis")
    parser.add_argument("--axis-2", type=float, nargs=2, metavar=("LOW", "HIGH"), help="range of the second axis")
    parser.add_argument("--max-steps", type=int, default=None, help="shorter episodes than the env's (quick looks)")
    # One thread by default, as in train.py: a second intra-op thread stalls as soon as another process
    # shares the two cores of a small machine (README, Decisions).
    parser.add_argument("--threads", type=int, default=1, help="torch intra-op threads (default 1)")
    parser.add_argument("--no-rollouts", action="store_true", help="skip the rollout figures")
    parser.add_argument(
        "--params", default="true", help="what the policies see as mu: true|nominal|noisy:SIGMA|sysid|learned:PATH"
    )
    parser.add_argument("--window", type=int, default=20, help="steps the system identification fits (20)")
    parser.add_argument("--every", type=int, default=20, help="steps between two estimates (20)")
    add_overwrite_option(parser)
    args = parser.parse_args(argv)
    try:
        args.params_spec = parse_params_source(args.params)
    except ValueError as err:
        raise ConfigError(f"--params: {err}") from None
    if args.window < 2 or args.every < 1:
        raise ConfigError(f"--window must be >= 2 and --every >= 1, got {args.window} and {args.every}")
    if args.cells < 1:
        raise ConfigError(f"--cells must be >= 1, got {args.cells}: the grid would be empty")
    try:
        check_seed(args.seed, "--seed")
    except ValueError as err:
        raise ConfigError(str(err)) from None
    for name in ("episodes_per_cell", "max_steps", "threads"):
        value = getattr(args, name)
        if value is not None and value < 1:
            raise ConfigError(f"--{name.replace('_', '-')} must be >= 1, got {value}")
    for name in ("axis_1", "axis_2"):
        value = getattr(args, name)
        if value is not None and not value[0] <= value[1]:
            raise ConfigError(f"--{name.replace('_', '-')} must be LOW <= HIGH, got {value[0]} {value[1]}")
    if args.axes is not None and len(args.axes) > 2:
        raise ConfigError(f"--axes names one parameter (a curve) or two (a map), got {len(args.axes)}")
    check_outputs(args.out, OUTPUTS, _inputs(args), args.overwrite)
    return args


def _inputs(args) -> dict[str, Any]:
    """What the outputs are made of: the RUN arguments (relative to ``--out``) and every argument that changes them."""
    spec = args.params_spec
    return {
        "runs": run_inputs(args.runs, args.out),
        "params": f"learned:{input_path(spec.path, args.out)}" if spec.kind == "learned" else spec.label,
        "window": args.window if spec.kind == "sysid" else None,
        "every": args.every if spec.kind in ("sysid", "learned") else None,
        "rollouts": not args.no_rollouts,
        **{key: getattr(args, key) for key in ("cells", "episodes_per_cell", "seed", "axes", "axis_1", "axis_2")},
        "max_steps": args.max_steps,
    }


def _prepare(args) -> tuple[list[EvaluatedRun], tuple[GridAxis, ...], int]:
    runs = [_load(path) for path in find_runs(args.runs)]
    envs = sorted({run.env_cfg.get("name", "?") for run in runs})
    if len(envs) > 1:
        raise ConfigError(
            f"the runs are of different envs ({', '.join(envs)}): their maps and difference maps cannot be "
            "shared; evaluate each env's runs separately"
        )
    env_cfg = runs[0].env_cfg
    try:
        axes = map_axes(env_cfg, args.axes)
    except ValueError as err:
        raise ConfigError(f"--axes: {err}" if args.axes else str(err)) from None
    if len(axes) == 1 and args.axis_2 is not None:
        raise ConfigError(f"--axis-2: the curve over {axes[0].name} has one axis; its range is --axis-1")
    axes = tuple(
        GridAxis(axis.name, *override) if override is not None else axis
        for axis, override in zip(axes, (args.axis_1, args.axis_2)[: len(axes)], strict=True)
    )
    episodes = args.episodes_per_cell or map_episodes_per_cell(env_cfg)
    try:
        args.params_spec.check_env(runs[0].env_cfg)
    except ValueError as err:
        raise ConfigError(f"--params: {err}") from None
    return runs, axes, episodes  # type: ignore[return-value]


def _maps_by_agent(runs: list[EvaluatedRun], key: str = "return_mean") -> dict[str, np.ndarray]:
    by_agent: dict[str, list[np.ndarray]] = defaultdict(list)
    for run in runs:
        by_agent[run.agent].append(run.grid[key].numpy())
    return {agent: np.mean(maps, axis=0) for agent, maps in sorted(by_agent.items())}


def _transform_factory(args, env_cfg):
    """A builder of fresh transforms of ``--params`` (``None`` for the true mu)."""
    if args.params_spec.kind == "true":
        return None
    spec, window, every, seed = args.params_spec, args.window, args.every, args.seed
    if args.max_steps is not None:  # the gyre's observation holds k / max_steps: the estimator must know it
        env_cfg = {**env_cfg, "max_steps": args.max_steps}
    return lambda: make_params_transform(spec, env_cfg, window=window, every=every, seed=seed)


def _figures(
    runs: list[EvaluatedRun], axes, values, out: Path, rollouts: bool, max_steps: int | None, transform=None
) -> None:
    env_cfg, env_name = runs[0].env_cfg, runs[0].env_cfg.get("name", "env")
    box = _training_box(env_cfg, axes)
    if len(axes) == 1:
        _curve_figure(runs, axes[0].name, values[0].numpy(), box[0], out, env_name)
    else:
        _map_figures(runs, axes, values, box, out, env_name)
    if not rollouts:
        return
    first_seed = {}
    for run in sorted(runs, key=lambda r: (r.agent, r.seed)):
        first_seed.setdefault(run.agent, run.policy)
    draw = resolve_system(env_cfg["system"]).rollout_figures
    if draw is None:
        return
    for stem, fig in import_object(draw)(env_cfg, first_seed, max_steps=max_steps, transform=transform).items():
        save_figure(fig, out / f"{stem}_{env_name}.png")


def _seeds_label(agent: str, seeds: int) -> str:
    return f"{agent} ({seeds} seed{'s' if seeds > 1 else ''})"


def _curve_figure(runs: list[EvaluatedRun], name: str, values: np.ndarray, box, out: Path, env_name: str) -> None:
    """``generalization_<env>.png``: each agent's return against the one parameter, and the differences."""
    curves: dict[str, list[np.ndarray]] = defaultdict(list)
    for run in runs:
        curves[run.agent].append(run.grid["return_mean"].numpy())
    titled = {_seeds_label(agent, len(c)): np.stack(c) for agent, c in sorted(curves.items())}
    fig = generalization_curve_figure(
        titled, (name, values), box, difference_maps(_maps_by_agent(runs)),
        suptitle=f"{env_name}: the return against {name}, inside and outside the training range",
    )  # fmt: skip
    save_figure(fig, out / f"generalization_{env_name}.png")


def _map_figures(runs: list[EvaluatedRun], axes, values, box, out: Path, env_name: str) -> None:
    axis_1, axis_2 = ((a.name, v.numpy()) for a, v in zip(axes, values, strict=True))
    (out / "maps").mkdir(exist_ok=True)
    for run in runs:
        title = f"{env_name} {run.label}"
        fig = map_grid_figure({title: run.grid["return_mean"].numpy()}, axis_1, axis_2, {title: box})
        save_figure(fig, out / "maps" / f"{env_name}_{run.agent}_seed{run.seed}.png")
    means = _maps_by_agent(runs)
    seeds = Counter(run.agent for run in runs)
    titled = {_seeds_label(agent, seeds[agent]): m for agent, m in means.items()}
    save_figure(
        map_grid_figure(
            titled, axis_1, axis_2, dict.fromkeys(titled, box), suptitle=f"{env_name}: mean over seeds of the return"
        ),
        out / f"mean_maps_{env_name}.png",
    )
    if resolve_system(runs[0].env_cfg.get("system")).terminates:
        reach = {_seeds_label(agent, seeds[agent]): m for agent, m in _maps_by_agent(runs, "reach_rate").items()}
        save_figure(
            map_grid_figure(
                reach, axis_1, axis_2, dict.fromkeys(reach, box), label="reach rate",
                suptitle=f"{env_name}: mean over seeds of the share of episodes that reach the goal",
            ),
            out / f"reach_maps_{env_name}.png",
        )  # fmt: skip
    diffs = difference_maps(means)
    if diffs:
        save_figure(
            map_grid_figure(
                diffs, axis_1, axis_2, dict.fromkeys(diffs, box), label="return difference", diverging=True,
                suptitle=f"{env_name}: differences of the mean maps (blue: the first agent better)",
            ),
            out / f"difference_maps_{env_name}.png",
        )  # fmt: skip


def difference_maps(means: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """``hyperl - <agent>`` for every other agent, then each hypernetwork agent minus its MLP counterpart.

    Example:
        >>> means = {"hyperl": np.zeros(2), "td3": np.ones(2), "hyperl_sac": np.ones(2), "sac": np.zeros(2)}
        >>> sorted(difference_maps(means))
        ['hyperl - hyperl_sac', 'hyperl - sac', 'hyperl - td3', 'hyperl_sac - sac']
    """
    diffs = {}
    if REFERENCE_AGENT in means:
        diffs = {
            f"{REFERENCE_AGENT} - {a}": means[REFERENCE_AGENT] - m for a, m in means.items() if a != REFERENCE_AGENT
        }
    diffs |= {f"{a} - {b}": means[a] - means[b] for a, b in COUNTERPARTS.items() if a in means and b in means}
    return diffs


def main(argv: list[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_flush_denormal(True)
    try:
        args = _parse(argv)
        runs, axes, episodes = _prepare(args)
    except ConfigError as err:
        fail(str(err))
    torch.set_num_threads(args.threads)
    values = grid_values(axes, args.cells)
    grid = {a.name: v for a, v in zip(axes, values, strict=True)}
    box = _training_box(runs[0].env_cfg, axes)
    rows: list[list[Any]] = []
    timings: list[dict[str, Any]] = []
    make_transform = _transform_factory(args, runs[0].env_cfg)
    source = args.params_spec.label
    # A system whose episodes end early (the gyre's goal) gets each cell's reach rate and steps to reach too.
    reach = resolve_system(runs[0].env_cfg.get("system")).terminates
    for run in tqdm(runs, desc="grids", unit="run"):
        start, cpu = time.perf_counter(), time.process_time()
        run.grid = evaluate_grid(
            run.env_cfg, run.policy, grid, episodes, seed=args.seed, max_steps=args.max_steps,
            transform=make_transform() if make_transform is not None else None,
        )  # fmt: skip
        timings.append(
            {"run": str(run.path), "agent": run.agent, "seed": run.seed,
             "seconds": round(time.perf_counter() - start, 2), "cpu_seconds": round(time.process_time() - cpu, 2)}
        )  # fmt: skip
        cells = args.cells ** len(axes)
        log.info("%s: %d cells x %d episodes in %.1f s", run.label, cells, episodes, timings[-1]["seconds"])
        columns = tuple(run.grid[a.name].numpy() for a in axes)
        inside = _in_box(columns, box)
        for cell in np.ndindex(*columns[0].shape):  # the CSV's rows: one per cell of the one or two axes
            rows.append(
                [run.env_cfg.get("name"), run.agent, run.seed, *(f"{c[cell]:.6g}" for c in columns),
                 f"{float(run.grid['return_mean'][cell]):.6g}", f"{float(run.grid['return_std'][cell]):.6g}",
                 episodes, bool(inside[cell]), str(run.path), source,
                 *((f"{float(run.grid[k][cell]):.6g}" for k in REACH_COLUMNS) if reach else ())]
            )  # fmt: skip
    header = ["env", "agent", "seed", *(a.name for a in axes), *COLUMNS_AFTER_AXES, "run", "params_source"]
    header += REACH_COLUMNS if reach else []
    settings = {
        "cells": args.cells,
        "episodes_per_cell": episodes,
        "seed": args.seed,
        "max_steps": args.max_steps,
        "axes": [vars(a) for a in axes],
        "params_source": source,
        "window": args.window if args.params_spec.kind == "sysid" else None,
        "every": args.every if args.params_spec.kind in ("sysid", "learned") else None,
        "torch_threads": torch.get_num_threads(),
        "grids": timings,
    }
    try:  # all files or none
        with staged_outputs(args.out) as scratch:
            rollouts = not args.no_rollouts
            _figures(runs, axes, values, scratch, rollouts, max_steps=args.max_steps, transform=make_transform)
            write_csv(scratch / "generalization.csv", header, rows)
            (scratch / "evaluation.json").write_text(json.dumps(settings, indent=2))
    except OSError as err:
        fail(f"cannot write {err.filename or args.out}: {os_error(err)}")
    log.info("wrote %s (%d runs x %d cells)", args.out / "generalization.csv", len(runs), args.cells ** len(axes))
    return 0

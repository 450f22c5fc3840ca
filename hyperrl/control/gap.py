"""The optimality gap: every trained policy against MPC, open loop, zero and random control, same instances.

``python -m hyperrl.control RUN... --episodes N --out DIR`` (see :func:`main`) writes

- ``oc_gap.csv``: ``env, agent, seed, episodes, return_mean, return_std, normalized, seconds_per_step``,
  one row per trained policy (``seed`` = its training seed) and per reference controller (``mpc``,
  ``open_loop``, ``zero``, ``random``; empty seed). ``normalized = (R - R_random) / (R_mpc - R_random)``
  is the share of the improvement over random actions that MPC achieves which the row reaches;
  ``seconds_per_step`` is the controller's online compute per control step for the whole batch of N
  instances (a policy's forward pass, MPC's planning), in CPU seconds of the process (robust to other
  processes sharing the machine), over the steps until the last episode ended;
- ``oc_episodes.csv``: one row per controller and instance (return, length, the instance's mu and its
  initial observation), which shows that every row faced the same instances;
- ``oc_gap.md`` (table per agent, mean and spread over seeds), ``oc_gap.png`` (bar chart) and
  ``oc_gap.json`` (settings, seeds present, wall times).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import shutil
import tempfile
import time
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from hyperrl.cli import UsageError
from hyperrl.control.core import mpc, open_loop, policy_rollout, replay, start_state
from hyperrl.control.planners import PlannerSettings
from hyperrl.envs import ParametricEnv, make_env, resolve_system
from hyperrl.envs.factory import env_keywords
from hyperrl.evaluation import rollout_returns
from hyperrl.policy import POLICY_FILE, load_policy, read_policy_record

__all__ = ["PolicyRun", "MethodResult", "find_policy_runs", "compare", "gap_rows", "write_outputs", "CSV_COLUMNS"]

logger = logging.getLogger(__name__)

CSV_COLUMNS = ["env", "agent", "seed", "episodes", "return_mean", "return_std", "normalized", "seconds_per_step"]
REFERENCES = ("mpc", "open_loop", "zero", "random")
AGENT_ORDER = ["hyperl", "td3_huber", "td3", "td3_2layers", "td3_nomu"]


@dataclass(frozen=True)
class PolicyRun:
    """A trained policy file and what its record says about it."""

    path: Path
    agent: str
    seed: int | None
    env_cfg: dict[str, Any]

    @property
    def env_name(self) -> str:
        return str(self.env_cfg.get("name", self.env_cfg.get("system")))


@dataclass
class MethodResult:
    """One controller's episodes on the shared instances."""

    agent: str
    seed: int | None
    returns: torch.Tensor
    lengths: torch.Tensor
    seconds_per_step: float
    wall_seconds: float
    first_params: torch.Tensor = field(repr=False)
    first_observation: torch.Tensor = field(repr=False)


def find_policy_runs(paths: Sequence[str | Path], *, include_unfinished: bool = False) -> list[PolicyRun]:
    """The policy files under ``paths`` (``actor.pt`` files, run folders, or folders searched recursively).

    A run counts as finished when its folder holds ``summary.json``; unfinished runs (their ``actor.pt``
    is rewritten at every checkpoint) are skipped unless ``include_unfinished``. Raises
    :class:`~hyperrl.cli.UsageError` when a path does not exist, nothing is found, or the runs belong to
    different envs.
    """
    files: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_file():
            files.append(path)
        elif path.is_dir():
            files.extend(sorted(path.rglob(POLICY_FILE)))
        else:
            raise UsageError(f"{path} does not exist")
    unique = list(dict.fromkeys(f.resolve() for f in files))
    finished = [f for f in unique if include_unfinished or (f.parent / "summary.json").exists()]
    skipped = len(unique) - len(finished)
    if skipped:
        logger.warning("skipping %d unfinished run(s) (no summary.json beside actor.pt)", skipped)
    if not finished:
        where = ", ".join(str(p) for p in paths)
        raise UsageError(f"no finished runs (actor.pt with summary.json) found under {where}")
    runs = []
    for f in finished:
        try:
            record = read_policy_record(f)
        except (ValueError, FileNotFoundError) as err:
            raise UsageError(str(err)) from None
        runs.append(PolicyRun(f, str(record["agent"]), record.get("seed"), dict(record["env"])))
    by_env: dict[str, int] = defaultdict(int)
    for run in runs:
        by_env[run.env_name] += 1
    if len(by_env) > 1:
        listing = ", ".join(f"{name} ({count} runs)" for name, count in sorted(by_env.items()))
        raise UsageError(f"the runs belong to different envs: {listing}; compare one env at a time")
    reference = _effective_env_config(runs[0].env_cfg)
    for run in runs[1:]:
        if _effective_env_config(run.env_cfg) != reference:
            raise UsageError(f"{run.path} was trained on a different {run.env_name} configuration than {runs[0].path}")
    return sorted(runs, key=_run_order)


def _plain(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else value


def _effective_env_config(env_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``env_cfg`` with the env constructor's defaults filled in, so that an older record that left a key to
    its default and a newer one that spells it out compare equal when they describe the same env."""
    try:
        keywords = env_keywords(resolve_system(env_cfg.get("system")))
    except ValueError as err:
        raise UsageError(str(err)) from None
    full: dict[str, Any] = {
        name: parameter.default for name, parameter in keywords.items() if parameter.default is not parameter.empty
    }
    full.update(env_cfg)
    return {k: _plain(v) for k, v in full.items()}


def _run_order(run: PolicyRun) -> tuple:
    rank = AGENT_ORDER.index(run.agent) if run.agent in AGENT_ORDER else len(AGENT_ORDER)
    return (rank, run.agent, -1 if run.seed is None else run.seed, str(run.path))


def _result(
    name: str, seed: int | None, rollout: TensorDictBase, controller_seconds: float, wall: float
) -> MethodResult:
    stats = rollout_returns(rollout)
    lengths = stats["length"]
    active_steps = max(int(lengths.max()), 1)
    return MethodResult(
        agent=name,
        seed=seed,
        returns=stats["return"].detach().cpu().double(),
        lengths=lengths.cpu(),
        seconds_per_step=controller_seconds / active_steps,
        wall_seconds=wall,
        first_params=rollout["params"][..., 0, :].detach().cpu().double(),
        first_observation=rollout["observation"][..., 0, :].detach().cpu().double(),
    )


def compare(
    runs: Sequence[PolicyRun],
    *,
    episodes: int,
    seed: int,
    mpc_settings: PlannerSettings,
    open_loop_iterations: int | None,
    max_steps: int | None = None,
    device: str = "cpu",
) -> tuple[list[MethodResult], ParametricEnv]:
    """Evaluate every run and the reference controllers on the same ``episodes`` instances.

    The instances (mu and the full initial state, after the KS burn-in) come from one reset of
    ``make_env(env_cfg, batch_size=episodes, seed=seed)``; every controller starts from
    ``env.reset`` of exactly those. ``open_loop_iterations=None`` leaves the open loop out.
    """
    env_cfg = runs[0].env_cfg
    env = make_env(env_cfg, batch_size=episodes, seed=seed, device=device, max_steps=max_steps)
    instances = start_state(env, env.reset())
    results: list[MethodResult] = []

    def fresh() -> TensorDictBase:
        return env.reset(instances.clone())

    for run in runs:
        start = time.perf_counter()
        policy = load_policy(run.path, device=device)
        rollout, seconds = policy_rollout(env, fresh(), policy)
        results.append(_result(run.agent, run.seed, rollout, seconds, time.perf_counter() - start))
        logger.info("%s seed %s: %.2f", run.agent, run.seed, float(results[-1].returns.mean()))

    start = time.perf_counter()
    rollout, seconds = mpc(env, fresh(), settings=mpc_settings, seed=seed, progress=True, return_seconds=True)
    results.append(_result("mpc", None, rollout, seconds, time.perf_counter() - start))
    logger.info("mpc: %.2f in %.0f s", float(results[-1].returns.mean()), results[-1].wall_seconds)

    if open_loop_iterations is not None:
        start = time.perf_counter()
        rollout, seconds = open_loop(env, fresh(), iterations=open_loop_iterations, return_seconds=True, progress=True)
        # An open loop plans once, before the episode: its compute is spread over the episode's steps.
        results.append(_result("open_loop", None, rollout, seconds, time.perf_counter() - start))

    shape = (episodes, env.max_steps, env.action_dim)
    start = time.perf_counter()
    results.append(_result("zero", None, replay(env, fresh(), torch.zeros(shape)), 0.0, time.perf_counter() - start))
    generator = torch.Generator().manual_seed(seed)
    random_actions = 2 * torch.rand(shape, generator=generator) - 1
    start = time.perf_counter()
    results.append(_result("random", None, replay(env, fresh(), random_actions), 0.0, time.perf_counter() - start))
    return results, env


def gap_rows(results: Sequence[MethodResult], env_name: str) -> list[dict[str, Any]]:
    """The rows of ``oc_gap.csv``: one per result, normalised between random (0) and MPC (1)."""
    by_name = {r.agent: r for r in results if r.seed is None}
    r_random, r_mpc = float(by_name["random"].returns.mean()), float(by_name["mpc"].returns.mean())
    span = r_mpc - r_random
    rows = []
    for r in results:
        mean = float(r.returns.mean())
        rows.append(
            {
                "env": env_name,
                "agent": r.agent,
                "seed": "" if r.seed is None else r.seed,
                "episodes": int(r.returns.numel()),
                "return_mean": mean,
                "return_std": float(r.returns.std(unbiased=False)),
                "normalized": (mean - r_random) / span if span else math.nan,
                "seconds_per_step": r.seconds_per_step,
            }
        )
    return rows


def _aggregate(rows: Sequence[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per agent: mean and spread over seeds (trained agents) or over episodes (reference controllers)."""
    groups: dict[str, list[dict[str, Any]]] = defaultdict(list)
    for row in rows:
        groups[row["agent"]].append(row)
    out = []
    for agent, group in groups.items():
        returns = torch.tensor([g["return_mean"] for g in group], dtype=torch.float64)
        normalized = torch.tensor([g["normalized"] for g in group], dtype=torch.float64)
        trained = group[0]["seed"] != ""
        out.append(
            {
                "agent": agent,
                "trained": trained,
                "seeds": sorted(g["seed"] for g in group) if trained else [],
                "return_mean": float(returns.mean()),
                "return_spread": float(returns.std(unbiased=False)) if trained else group[0]["return_std"],
                "normalized": float(normalized.mean()),
                "normalized_spread": float(normalized.std(unbiased=False)) if trained else 0.0,
                "normalized_values": normalized.tolist(),
                "seconds_per_step": float(sum(g["seconds_per_step"] for g in group) / len(group)),
            }
        )
    return out


def _ratio(value: float) -> str:
    return f"{value:,.0f}x" if value >= 10 else f"{value:.2g}x"


def format_markdown(rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The comparison as a markdown table, best normalised score first."""
    table = sorted(_aggregate(rows), key=lambda a: -a["normalized"])
    mpc_seconds = next(a["seconds_per_step"] for a in table if a["agent"] == "mpc")
    n = meta["episodes"]
    lines = [
        f"### {meta['env']}: optimality gap on {n} instances (seed {meta['seed']})",
        "",
        "| controller | seeds | return | normalized | seconds per step | MPC compute / this |",
        "|---|---|---:|---:|---:|---:|",
    ]
    for a in table:
        seeds = ",".join(str(s) for s in a["seeds"]) if a["trained"] else "-"
        normalized = f"{a['normalized']:.3f}" + (f" ± {a['normalized_spread']:.3f}" if a["trained"] else "")
        ratio = _ratio(mpc_seconds / a["seconds_per_step"]) if a["seconds_per_step"] > 0 else "-"
        seconds = f"{a['seconds_per_step']:.2e}" if a["seconds_per_step"] > 0 else "0"
        lines.append(
            f"| {a['agent']} | {seeds} | {a['return_mean']:.1f} ± {a['return_spread']:.1f} | {normalized} | "
            f"{seconds} | {ratio} |"
        )
    lines += [
        "",
        "return: trained agents, mean ± std over seeds of each seed's mean over the instances; references, mean ± "
        "std over the instances. normalized = (R - R_random) / (R_mpc - R_random), per seed, then mean ± std "
        f"over seeds. seconds per step: the controller's online compute (CPU seconds) per control step for the "
        f"batch of {n} instances (policy forward pass, or MPC planning; open loop: its one optimisation spread "
        "over the steps).",
        "",
    ]
    return "\n".join(lines)


def plot_gap(rows: Sequence[dict[str, Any]], meta: dict[str, Any], path: Path, floor: float = -1.0) -> None:
    """Bar chart of the normalised score per controller: the mean over seeds as a bar, each seed as a dot.

    Scores below ``floor`` (a policy far worse than random actions, e.g. a diverging KS controller) are
    drawn at the floor with a ``<`` marker, and the bar is labelled with its value, so that one broken seed
    does not squash the interesting range between random (0) and MPC (1).
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    table = sorted(_aggregate(rows), key=lambda a: -a["normalized"])
    fig, ax = plt.subplots(figsize=(7.5, 0.42 * len(table) + 1.5))
    positions = list(range(len(table)))
    colours = ["tab:gray" if not a["trained"] else "tab:blue" for a in table]
    means = [a["normalized"] for a in table]
    ax.barh(positions, [max(m, floor) for m in means], color=colours, alpha=0.8)
    for y, a, m in zip(positions, table, means, strict=True):
        values = a["normalized_values"] if a["trained"] else []
        inside = [v for v in values if v >= floor]
        outside = [v for v in values if v < floor]
        if inside:
            ax.scatter(inside, [y] * len(inside), color="black", s=12, zorder=3)
        if outside:
            ax.scatter([floor] * len(outside), [y] * len(outside), color="black", marker="<", s=22, zorder=3)
        ax.text(1.27, y, f"{m:.2f}", va="center", ha="right", fontsize=8)
    ax.axvline(0.0, color="black", linewidth=0.8)
    ax.axvline(1.0, color="tab:red", linewidth=0.8, linestyle="--")
    ax.set_xlim(floor - 0.05, 1.3)
    ax.set_yticks(positions, [a["agent"] for a in table])
    ax.invert_yaxis()
    ax.set_xlabel(f"normalized return: 0 = random actions, 1 = MPC (values below {floor:g} drawn at {floor:g})")
    ax.set_title(f"{meta['env']}: share of MPC's improvement over random, {meta['episodes']} instances")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def read_gap_csv(path: Path) -> list[dict[str, Any]]:
    """The rows of an ``oc_gap.csv``, with numbers as numbers (to redraw its chart or table)."""
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    numeric = ("return_mean", "return_std", "normalized", "seconds_per_step")
    for row in rows:
        row.update({k: float(row[k]) for k in numeric})
        row["episodes"] = int(row["episodes"])
        row["seed"] = int(row["seed"]) if row["seed"] != "" else ""
    return rows


def _episode_rows(results: Sequence[MethodResult], env: ParametricEnv, env_name: str) -> list[dict[str, Any]]:
    names = list(env.param_names)
    rows = []
    for r in results:
        for i in range(r.returns.numel()):
            row = {
                "env": env_name,
                "agent": r.agent,
                "seed": "" if r.seed is None else r.seed,
                "instance": i,
                "return": float(r.returns[i]),
                "length": int(r.lengths[i]),
            }
            row.update({name: float(r.first_params[i, j]) for j, name in enumerate(names)})
            row.update({f"obs{j}": float(v) for j, v in enumerate(r.first_observation[i].tolist())})
            rows.append(row)
    return rows


def _write_csv(path: Path, rows: Sequence[dict[str, Any]], columns: Sequence[str]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(columns))
        writer.writeheader()
        writer.writerows(rows)


def write_outputs(
    out: Path, results: Sequence[MethodResult], env: ParametricEnv, meta: dict[str, Any]
) -> list[dict[str, Any]]:
    """Write every output into a temporary folder beside ``out``, then move the files in: all or nothing."""
    env_name = meta["env"]
    rows = gap_rows(results, env_name)
    episodes = _episode_rows(results, env, env_name)
    meta = {**meta, "wall_seconds_per_controller": {f"{r.agent}/{r.seed}": r.wall_seconds for r in results}}
    out.parent.mkdir(parents=True, exist_ok=True)
    staging = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        _write_csv(staging / "oc_gap.csv", rows, CSV_COLUMNS)
        _write_csv(staging / "oc_episodes.csv", episodes, list(episodes[0]))
        (staging / "oc_gap.md").write_text(format_markdown(rows, meta))
        plot_gap(rows, meta, staging / "oc_gap.png")
        (staging / "oc_gap.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
        out.mkdir(parents=True, exist_ok=True)
        for item in staging.iterdir():
            os.replace(item, out / item.name)
    finally:
        shutil.rmtree(staging, ignore_errors=True)
    return rows

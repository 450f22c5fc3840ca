"""The optimality gap's tables and figure: what ``python -m hyperrl.control`` writes of the compared controllers.

``python -m hyperrl.control RUN... --episodes N --out DIR`` writes, through :func:`write_outputs`,

- ``oc_gap.csv``: ``env, agent, seed, episodes, return_mean, return_std, normalized, seconds_per_step``,
  one row per trained policy (``seed`` = its training seed) and per reference controller (``mpc``,
  ``open_loop``, ``zero``, ``random``; empty seed). ``normalized = (R - R_random) / (R_mpc - R_random)``
  is the share of the improvement over random actions that MPC achieves which the row reaches;
  ``seconds_per_step`` is the controller's online compute per control step for the whole batch of N
  instances (a policy's forward pass, MPC's planning), in CPU seconds of the process (robust to other
  processes sharing the machine), over the steps until the last episode ended; then, for a system whose
  episodes can end early (:attr:`~hyperrl.envs.ParametricEnv.terminates`: the gyre's goal), ``reach_rate``
  (the share of the episodes that terminated before the time limit), ``steps_to_reach`` (the median length of
  those), and the cost split ``return_reached`` and ``return_not_reached`` (the mean return of the episodes
  that reached, and of those that never did); empty where the system cannot terminate, or no episode falls
  in the group;
- ``oc_episodes.csv``: one row per controller and instance (return, length, the instance's mu and its
  initial observation), which shows that every row faced the same instances;
- ``oc_gap.md`` (table per agent, mean and spread over seeds), ``oc_gap.png`` (bar chart) and
  ``oc_gap.json`` (settings, seeds present, wall times).
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import torch

from hyperrl.common.files import write_csv
from hyperrl.common.outputs import staged_outputs
from hyperrl.control.gap import MethodResult
from hyperrl.envs import ParametricEnv

__all__ = [
    "CSV_COLUMNS",
    "REACH_COLUMNS",
    "gap_rows",
    "reach_columns",
    "format_markdown",
    "plot_gap",
    "read_gap_csv",
    "write_outputs",
]

REACH_COLUMNS = ["reach_rate", "steps_to_reach", "return_reached", "return_not_reached"]
# The columns every oc_gap.csv has had come first, in their order; the reach columns after them.
CSV_COLUMNS = [
    "env", "agent", "seed", "episodes", "return_mean", "return_std", "normalized", "seconds_per_step", *REACH_COLUMNS
]  # fmt: skip


def reach_columns(result: MethodResult, terminates: bool) -> dict[str, float | None]:
    """How often ``result``'s episodes terminated (reached the goal), how fast, and the return of each group.

    ``None`` (an empty cell) for every column where the system cannot terminate, and for the statistics of an
    empty group (no episode reached: no steps to reach).

    Example:
        >>> import torch
        >>> from hyperrl.control.gap import MethodResult
        >>> r = MethodResult("mpc", None, torch.tensor([-1.0, -3.0, -8.0]), torch.tensor([10, 20, 50]),
        ...                  torch.tensor([True, True, False]), 0.0, 0.0, torch.zeros(3, 1), torch.zeros(3, 1))
        >>> reach_columns(r, terminates=True)
        {'reach_rate': 0.6666666666666666, 'steps_to_reach': 15.0, 'return_reached': -2.0, 'return_not_reached': -8.0}
    """
    if not terminates:
        return dict.fromkeys(REACH_COLUMNS)
    reached = result.terminated.bool()

    def mean(values: torch.Tensor) -> float | None:
        return float(values.double().mean()) if values.numel() else None

    steps = result.lengths[reached].double()
    return {
        "reach_rate": float(reached.double().mean()),
        "steps_to_reach": float(steps.quantile(0.5)) if steps.numel() else None,
        "return_reached": mean(result.returns[reached]),
        "return_not_reached": mean(result.returns[~reached]),
    }


def gap_rows(results: Sequence[MethodResult], env_name: str, terminates: bool = False) -> list[dict[str, Any]]:
    """The rows of ``oc_gap.csv``: one per result, normalised between random (0) and MPC (1).

    ``terminates``: the system's episodes can end early (its class's ``terminates``), so the reach columns are filled.
    """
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
                **reach_columns(r, terminates),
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
                **{k: _mean_of_present([g.get(k) for g in group]) for k in REACH_COLUMNS},
            }
        )
    return out


def _mean_of_present(values: Sequence[Any]) -> float | None:
    present = [float(v) for v in values if v is not None and v != ""]
    return sum(present) / len(present) if present else None


def _ratio(value: float) -> str:
    return f"{value:,.0f}x" if value >= 10 else f"{value:.2g}x"


def format_markdown(rows: Sequence[dict[str, Any]], meta: dict[str, Any]) -> str:
    """The comparison as a markdown table, best normalised score first."""
    table = sorted(_aggregate(rows), key=lambda a: -a["normalized"])
    mpc_seconds = next(a["seconds_per_step"] for a in table if a["agent"] == "mpc")
    n = meta["episodes"]
    reach = any(a["reach_rate"] is not None for a in table)  # a system whose episodes can end at a goal
    lines = [
        f"### {meta['env']}: optimality gap on {n} instances (seed {meta['seed']})",
        "",
        "| controller | seeds | return | normalized | seconds per step | MPC compute / this |"
        + (" reached | steps to reach | return reached / not |" if reach else ""),
        "|---|---|---:|---:|---:|---:|" + ("---:|---:|---:|" if reach else ""),
    ]
    for a in table:
        seeds = ",".join(str(s) for s in a["seeds"]) if a["trained"] else "-"
        normalized = f"{a['normalized']:.3f}" + (f" ± {a['normalized_spread']:.3f}" if a["trained"] else "")
        ratio = _ratio(mpc_seconds / a["seconds_per_step"]) if a["seconds_per_step"] > 0 else "-"
        seconds = f"{a['seconds_per_step']:.2e}" if a["seconds_per_step"] > 0 else "0"
        lines.append(
            f"| {a['agent']} | {seeds} | {a['return_mean']:.1f} ± {a['return_spread']:.1f} | {normalized} | "
            f"{seconds} | {ratio} |" + (_reach_cells(a) if reach else "")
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
    if reach:
        lines[-1:-1] = [
            "",
            "reached: the share of the instances whose episode ended at the goal before the time limit; steps to "
            "reach: the median episode length of those; return reached / not: the mean return of the episodes that "
            "reached and of those that never did (- where there are none). Trained agents: the mean over seeds of "
            "each seed's number.",
        ]
    return "\n".join(lines)


def _reach_cells(a: dict[str, Any]) -> str:
    def shown(value: float | None, spec: str) -> str:
        return "-" if value is None else format(value, spec)

    split = f"{shown(a['return_reached'], '.1f')} / {shown(a['return_not_reached'], '.1f')}"
    return f" {shown(a['reach_rate'], '.0%')} | {shown(a['steps_to_reach'], '.0f')} | {split} |"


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
        # files written before the reach columns have none; an empty cell is a system that cannot terminate
        row.update({k: float(row[k]) if row.get(k) else None for k in REACH_COLUMNS})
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


def write_outputs(
    out: Path, results: Sequence[MethodResult], env: ParametricEnv, meta: dict[str, Any]
) -> list[dict[str, Any]]:
    """Write every output into a temporary folder beside ``out``, then move the files in: all or nothing."""
    env_name = meta["env"]
    rows = gap_rows(results, env_name, terminates=type(env).terminates)
    episodes = _episode_rows(results, env, env_name)
    meta = {**meta, "wall_seconds_per_controller": {f"{r.agent}/{r.seed}": r.wall_seconds for r in results}}
    with staged_outputs(out) as scratch:
        write_csv(scratch / "oc_gap.csv", CSV_COLUMNS, rows)
        write_csv(scratch / "oc_episodes.csv", list(episodes[0]), episodes)
        (scratch / "oc_gap.md").write_text(format_markdown(rows, meta))
        plot_gap(rows, meta, scratch / "oc_gap.png")
        (scratch / "oc_gap.json").write_text(json.dumps(meta, indent=2, default=str) + "\n")
    return rows

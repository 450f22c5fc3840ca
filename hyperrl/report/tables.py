"""The report's tables: one row per (env, protocol, agent), the agent-against-agent comparisons, and their CSV.

The columns are :data:`COLUMNS`, then :data:`EXTRA_COLUMNS`; the comparisons' are :data:`COMPARISON_COLUMNS`.

An agent with fewer than :data:`~hyperrl.report.statistics.MIN_SEEDS` (3) seeds gets no interval and no
probability of improvement: its row keeps the means, the standard deviations and the final IQM (the mean of one
or two seeds), leaves ``final_iqm_low``, ``final_iqm_high`` and the ``p_improvement`` cells empty, and says why
in its ``note`` (:data:`FEW_SEEDS`). The same holds for a row whose reference agent has fewer than 3 seeds (no
``p_improvement``), and for a comparison where either agent has: the comparison stays in the table, with its
seeds and final IQMs, empty ``p_improvement`` cells and the note, so that a study still under way shows which
comparisons it is to answer.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Sequence

import numpy as np
from tqdm.auto import tqdm

from hyperrl.common.run_folder import REFERENCE_AGENT
from hyperrl.report.runs import Run, group_runs
from hyperrl.report.statistics import (
    DEFAULT_REPS,
    DEFAULT_SEED,
    MIN_SEEDS,
    iqm,
    iqm_with_interval,
    probability_of_improvement,
)

__all__ = [
    "PAPER_EPISODES",
    "PAPER_RESULTS",
    "COMPARISONS",
    "COMPARISON_COLUMNS",
    "COLUMNS",
    "EXTRA_COLUMNS",
    "FEW_SEEDS",
    "results_table",
    "comparison_table",
]

PAPER_EPISODES = 2000

# Paper Tables 1–4 (mean ± std over 5 seeds, 2000 training episodes), read from the paper source:
# (train mean, train std, eval mean, eval std).
PAPER_RESULTS: dict[str, dict[str, tuple[float, float, float, float]]] = {
    "ks": {
        "hyperl": (-180.41, 62.97, -175.33, 20.85),
        "td3": (-313.17, 116.74, -304.27, 63.11),
        "td3_huber": (-263.78, 93.49, -249.76, 37.31),
        "td3_2layers": (-344.13, 119.91, -344.52, 68.47),
        "td3_nomu": (-12522.60, 25874.76, -17473.19, 31416.09),
    },
    "ks_param": {
        "hyperl": (-223.70, 74.20, -210.50, 18.04),
        "td3": (-396.56, 133.33, -395.40, 92.77),
        "td3_huber": (-329.48, 94.98, -326.36, 30.47),
        "td3_2layers": (-450.86, 188.58, -446.20, 138.94),
        "td3_nomu": (-4598.64, 2294.87, -4222.67, 485.95),
    },
    "gyre": {
        "hyperl": (-40.08, 18.45, -39.16, 6.00),
        "td3": (-102.5, 60.46, -114.04, 41.10),
        "td3_huber": (-57.77, 26.708, -57.55, 10.82),
        "td3_2layers": (-131.81, 71.74, -131.48, 25.24),
        "td3_nomu": (-344.34, 131.50, -346.58, 25.93),
    },
    "gyre_param": {
        "hyperl": (-112.38, 70.55, -110.06, 16.05),
        "td3": (-398.12, 332.63, -430.34, 153.73),
        "td3_huber": (-147.08, 109.23, -152.05, 43.72),
        "td3_2layers": (-801.62, 576.11, -942.89, 245.60),
        "td3_nomu": (-457.47, 266.10, -441.75, 84.12),
    },
}

# (x, y, question): P(x > y) on the final evaluation returns, on every task and protocol where both have runs.
COMPARISONS = [
    ("hyperl_sac", "sac", "does the hypernetwork help SAC?"),
    ("hyperl_sac", "hyperl", "SAC or TD3 for the hypernetwork?"),
    ("sac", "td3", "SAC or TD3 for the MLP?"),
    ("hyperl_bf16", "hyperl", "does HypeRL-TD3 learn as well with bf16 matmuls?"),
    ("hyperl_sac_bf16", "hyperl_sac", "does HypeRL-SAC learn as well with bf16 matmuls?"),
]

COMPARISON_COLUMNS = [
    "env",
    "protocol",
    "x",
    "y",
    "seeds_x",
    "seeds_y",
    "final_iqm_x",
    "final_iqm_y",
    "p_improvement",
    "p_improvement_low",
    "p_improvement_high",
    "note",
]

COLUMNS = [
    "env",
    "agent",
    "seeds",
    "train_mean",
    "train_std",
    "eval_mean",
    "eval_std",
    "final_iqm",
    "final_iqm_low",
    "final_iqm_high",
    "p_improvement",
    "paper_train_mean",
    "paper_eval_mean",
]

EXTRA_COLUMNS = [
    "p_improvement_low",
    "p_improvement_high",
    "paper_train_std",
    "paper_eval_std",
    "protocol",
    "episodes",
    "actor_lr",
    "critic_lr",
    "note",
]

# The note of a row or comparison left without an interval estimate: an agent in it has fewer than 3 seeds.
FEW_SEEDS = f"n < {MIN_SEEDS}: no interval"


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    values = values[~np.isnan(values)]
    # std over seeds with ddof=0, as numpy's default (the paper does not say which it used)
    return (float(values.mean()), float(values.std())) if values.size else (math.nan, math.nan)


def _single(values: Iterable[float | None]) -> float:
    distinct = {v for v in values if v is not None and not math.isnan(v)}
    return distinct.pop() if len(distinct) == 1 else math.nan


def _seeds(scores: np.ndarray) -> int:
    """The seeds the statistics use: those with a final evaluation return."""
    return int(np.isfinite(scores).sum())


def results_table(
    runs: Sequence[Run], reference: str = REFERENCE_AGENT, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED
) -> list[dict[str, object]]:
    """One row per ``(env, protocol, agent)`` with the columns :data:`COLUMNS`, then the extra columns.

    The runs are taken as given (see :func:`select_runs`). ``p_improvement`` compares ``reference`` with the agent
    on the same env and protocol; it is NaN on the reference's own row or where the reference has no runs. The
    bootstrap is seeded by ``seed`` and the row, so the report is the same on every call. Where the agent or the
    reference has fewer than :data:`~hyperrl.report.statistics.MIN_SEEDS` seeds, the intervals and
    ``p_improvement`` are NaN and ``note`` says so (:data:`FEW_SEEDS`); ``note`` is empty otherwise.

    Example:
        >>> results_table([])
        []
    """
    groups = group_runs(runs)
    table = []
    for (env, protocol, agent), group in tqdm(groups.items(), desc="report: bootstrap", unit="row", disable=None):
        key = f"{env}/{protocol}/{agent}"
        train_mean, train_std = _mean_std(np.array([r.training_score for r in group]))
        eval_mean, eval_std = _mean_std(np.array([r.eval_score for r in group]))
        final = np.array([r.final_eval_return for r in group])
        notes = []
        if _seeds(final) >= MIN_SEEDS:
            final_iqm, iqm_low, iqm_high = iqm_with_interval(final, reps=reps, seed=seed, key=key)
        else:
            final_iqm, iqm_low, iqm_high = iqm(final), math.nan, math.nan
            notes.append(FEW_SEEDS)
        p_improvement = p_low = p_high = math.nan
        reference_runs = groups.get((env, protocol, reference))
        if reference_runs and agent != reference:
            reference_final = np.array([r.final_eval_return for r in reference_runs])
            if _seeds(reference_final) < MIN_SEEDS:
                notes.append(f"{reference} n < {MIN_SEEDS}: no P({reference} > agent)")
            elif not notes:
                p_improvement, p_low, p_high = probability_of_improvement(
                    reference_final, final, reps=reps, seed=seed, key=key
                )
        paper = PAPER_RESULTS.get(env, {}).get(agent, (math.nan,) * 4)
        table.append(
            {
                "env": env,
                "agent": agent,
                "seeds": len(group),
                "train_mean": train_mean,
                "train_std": train_std,
                "eval_mean": eval_mean,
                "eval_std": eval_std,
                "final_iqm": final_iqm,
                "final_iqm_low": iqm_low,
                "final_iqm_high": iqm_high,
                "p_improvement": p_improvement,
                "paper_train_mean": paper[0],
                "paper_eval_mean": paper[2],
                "p_improvement_low": p_low,
                "p_improvement_high": p_high,
                "paper_train_std": paper[1],
                "paper_eval_std": paper[3],
                "protocol": protocol,
                "episodes": _budget(group),
                "actor_lr": _single(r.actor_lr for r in group),
                "critic_lr": _single(r.critic_lr for r in group),
                "note": "; ".join(notes),
            }
        )
    return table


def comparison_table(
    runs: Sequence[Run],
    results: Sequence[dict[str, object]],
    comparisons: Sequence[tuple[str, str, str]] = COMPARISONS,
    reps: int = DEFAULT_REPS,
    seed: int = DEFAULT_SEED,
) -> list[dict[str, object]]:
    """One row per ``(env, protocol)`` and comparison ``(x, y, _)`` where both agents have runs: P(x > y) (rliable).

    ``results`` is :func:`results_table` of the same runs, whose final IQMs the rows repeat. The bootstrap is
    seeded by ``seed`` and the row, as in :func:`results_table`. Where x or y has fewer than
    :data:`~hyperrl.report.statistics.MIN_SEEDS` seeds the row is kept with NaN ``p_improvement`` cells and the
    ``note`` :data:`FEW_SEEDS`; ``note`` is empty otherwise.

    Example:
        >>> comparison_table([], [])
        []
    """
    groups = group_runs(runs)
    finals = {key: np.array([r.final_eval_return for r in group]) for key, group in groups.items()}
    iqms = {(r["env"], r["protocol"], r["agent"]): r["final_iqm"] for r in results}
    table = []
    for env, protocol in dict.fromkeys((env, protocol) for env, protocol, _ in groups):
        for x, y, _ in comparisons:
            if (env, protocol, x) not in finals or (env, protocol, y) not in finals:
                continue
            scores_x, scores_y = finals[(env, protocol, x)], finals[(env, protocol, y)]
            key = f"{env}/{protocol}/{x}>{y}"
            few = min(_seeds(scores_x), _seeds(scores_y)) < MIN_SEEDS
            if few:
                p = low = high = math.nan
            else:
                p, low, high = probability_of_improvement(scores_x, scores_y, reps=reps, seed=seed, key=key)
            table.append(
                {
                    "env": env,
                    "protocol": protocol,
                    "x": x,
                    "y": y,
                    "seeds_x": len(scores_x),
                    "seeds_y": len(scores_y),
                    "final_iqm_x": iqms[(env, protocol, x)],
                    "final_iqm_y": iqms[(env, protocol, y)],
                    "p_improvement": p,
                    "p_improvement_low": low,
                    "p_improvement_high": high,
                    "note": FEW_SEEDS if few else "",
                }
            )
    return table


def _budget(group: Sequence[Run]) -> int:
    """The training budget in episodes (the protocol's ``total_episodes``); batched envs may overshoot it a little."""
    budgets = {int(r.protocol_settings.get("total_episodes") or r.episode.max()) for r in group}
    return max(budgets)

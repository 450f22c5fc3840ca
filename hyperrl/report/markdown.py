"""The report's tables as markdown: ``results.md`` (the layout of the paper's Tables 1–4) and its comparisons."""

from __future__ import annotations

import math
from collections.abc import Sequence

import numpy as np

from hyperrl.common.run_folder import REFERENCE_AGENT
from hyperrl.report.runs import AGENT_NOTES
from hyperrl.report.statistics import DEFAULT_REPS, DEFAULT_SEED, MIN_SEEDS
from hyperrl.report.tables import COMPARISONS, FEW_SEEDS, PAPER_EPISODES

__all__ = ["format_markdown", "format_comparisons"]


def format_comparisons(
    table: Sequence[dict[str, object]], comparisons: Sequence[tuple[str, str, str]] = COMPARISONS
) -> str:
    """The comparisons as one markdown table, empty when there are none."""
    if not table:
        return ""
    questions = {(x, y): question for x, y, question in comparisons}
    out = [
        "# Comparisons",
        "",
        "P(x > y): probability of improvement of x over y on the final evaluation returns (rliable), with its 95% "
        "stratified-bootstrap interval; final IQM as above.",
        "",
        "| task | protocol | question | x (seeds) | y (seeds) | final IQM x | final IQM y | P(x > y) [95% CI] |",
        "|---|---|---|---|---|---|---|---|",
    ]
    for r in table:
        out.append(
            f"| {r['env']} | {r['protocol']} | {questions.get((r['x'], r['y']), '')} "
            f"| {r['x']} ({r['seeds_x']}) | {r['y']} ({r['seeds_y']}) "
            f"| {_fmt(r['final_iqm_x'])} | {_fmt(r['final_iqm_y'])} "
            f"| {_interval(r['p_improvement'], r['p_improvement_low'], r['p_improvement_high'], r.get('note'))} |"
        )
    return "\n".join(out)


def _fmt(value: float, digits: int = 2) -> str:
    return "—" if value is None or math.isnan(value) else f"{value:.{digits}f}"


def _fmt_lr(value: float) -> str:
    return "—" if math.isnan(value) else np.format_float_scientific(value, trim="-", exp_digits=1)


def _interval(point: float, low: float, high: float, note: object = "", digits: int = 2) -> str:
    """``point [low, high]``; without an interval, the point (or ``—``) followed by the row's note."""
    if not math.isnan(point) and not math.isnan(low):
        return f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"
    text = _fmt(point, digits)
    return f"{text} ({note})" if note else text


def _few_seeds(row: dict[str, object]) -> bool:
    """Whether the row's own agent has too few seeds for an interval (its ``note`` says so)."""
    return FEW_SEEDS in str(row.get("note") or "")


def _pm(mean: float, std: float) -> str:
    return "—" if math.isnan(mean) else f"{mean:.2f} ± {std:.2f}"


def _best(rows: Sequence[dict[str, object]], column: str) -> float | None:
    # One or two seeds do not make an agent the best of a table: their rows are never bold.
    return max((r[column] for r in rows if not math.isnan(r[column]) and not _few_seeds(r)), default=None)


def format_markdown(
    table: Sequence[dict[str, object]],
    notes: Sequence[str] = (),
    reference: str = REFERENCE_AGENT,
    reps: int = DEFAULT_REPS,
    seed: int = DEFAULT_SEED,
) -> str:
    """One markdown table per (env, protocol), the best of each of our score columns in bold (as in the paper).

    ``notes`` (for example from :func:`select_runs`) are listed under the definitions.

    Example:
        >>> print(format_markdown([]).splitlines()[0])
        # Results
    """
    out = [
        "# Results",
        "",
        f"Per task and protocol, one row per agent; returns are negative costs, higher is better. "
        f"train: mean ± std over seeds of each run's mean training-episode return, warm-up episodes excluded. "
        f"eval: mean ± std over seeds of each run's mean over all its evaluations. "
        f"std is over seeds with ddof=0. "
        f"final IQM: interquartile mean over seeds of the final evaluation return (25% trimmed from each end: "
        f"the plain mean for 3 seeds, the middle 3 of 5), with a 95% stratified-bootstrap percentile interval "
        f"(rliable, {reps} resamples, seed {seed}). "
        f"P({reference} > agent): probability of improvement (Agarwal et al. 2021) of {reference} over the agent, "
        f"on the final evaluation returns, with its 95% bootstrap interval. "
        f"An agent with fewer than {MIN_SEEDS} seeds gets neither interval nor probability of improvement "
        f"(marked n < {MIN_SEEDS}: a bootstrap over one or two seeds only resamples them), and is never in bold. "
        f"paper: Tables 1–4 of the paper, mean ± std over 5 seeds after {PAPER_EPISODES} training episodes.",
        "",
    ]
    out += [f"- {note}" for note in notes]
    if notes:
        out.append("")
    for env, protocol in dict.fromkeys((row["env"], row["protocol"]) for row in table):
        rows = [row for row in table if row["env"] == env and row["protocol"] == protocol]
        episodes = sorted({row["episodes"] for row in rows})
        budget = f"{episodes[0]} training episodes" if len(episodes) == 1 else f"{episodes} training episodes"
        best = {column: _best(rows, column) for column in ("train_mean", "eval_mean", "final_iqm")}
        out += [
            f"## {env} (protocol {protocol}, {budget}; paper: {PAPER_EPISODES})",
            "",
            f"| agent | seeds | lr actor / critic | train (mean ± std) | eval (mean ± std) | final IQM [95% CI] "
            f"| P({reference} > agent) [95% CI] | paper train ({PAPER_EPISODES} ep.) "
            f"| paper eval ({PAPER_EPISODES} ep.) |",
            "|---|---|---|---|---|---|---|---|---|",
        ]
        for r in rows:
            cells = {
                "train_mean": _pm(r["train_mean"], r["train_std"]),
                "eval_mean": _pm(r["eval_mean"], r["eval_std"]),
                "final_iqm": _interval(
                    r["final_iqm"], r["final_iqm_low"], r["final_iqm_high"], FEW_SEEDS if _few_seeds(r) else ""
                ),
            }
            for column, text in cells.items():
                if best[column] is not None and r[column] == best[column]:
                    cells[column] = f"**{text}**"
            agent = f"{r['agent']} (sensitivity)" if r["agent"] in AGENT_NOTES else r["agent"]
            p_note = "" if r["agent"] == reference else r.get("note")  # the reference is never compared with itself
            out.append(
                f"| {agent} | {r['seeds']} | {_fmt_lr(r['actor_lr'])} / {_fmt_lr(r['critic_lr'])} "
                f"| {cells['train_mean']} | {cells['eval_mean']} | {cells['final_iqm']} "
                f"| {_interval(r['p_improvement'], r['p_improvement_low'], r['p_improvement_high'], p_note)} "
                f"| {_pm(r['paper_train_mean'], r['paper_train_std'])} "
                f"| {_pm(r['paper_eval_mean'], r['paper_eval_std'])} |"
            )
        out.append("")
        out += [f"- `{r['agent']}`: {AGENT_NOTES[r['agent']]}." for r in rows if r["agent"] in AGENT_NOTES]
        if any(r["agent"] in AGENT_NOTES for r in rows):
            out.append("")
    return "\n".join(out)

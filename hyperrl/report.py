"""Turn run folders into the paper's tables (1–4) with interval estimates, and the learning-curve figures.

Reads run folders only (``config.yaml``, ``metrics.csv``, ``summary.json``); it imports nothing else of the package
but the command-line conventions of :mod:`hyperrl.cli`.
For each task (env) and protocol, one row per agent:

- ``train_mean ± train_std``: over seeds, of the mean training-episode return, warm-up episodes excluded;
- ``eval_mean ± eval_std``: over seeds, of the mean over all evaluations of the evaluation return;
- ``final_iqm [final_iqm_low, final_iqm_high]``: the interquartile mean over seeds of the final evaluation return,
  with a 95% stratified-bootstrap interval (rliable);
- ``p_improvement``: the probability that hyperl improves on the agent (Agarwal et al. 2021), on the final
  evaluation returns;
- ``paper_train_mean``, ``paper_eval_mean``: the paper's Tables 1–4 (5 seeds, 2000 training episodes).

Then the questions the paper's single reference cannot answer, as agent-against-agent comparisons
(:data:`COMPARISONS`, written as ``comparisons.csv``): does the hypernetwork help SAC (``hyperl_sac`` against
``sac``), and does SAC help the hypernetwork and the MLP (``hyperl_sac`` against ``hyperl``, ``sac`` against ``td3``).

Runs without ``summary.json`` (unfinished) are left out unless asked for, and counted in the report.

    python -m hyperrl.report docs/results/cpu-quick/runs --out docs/results/cpu-quick/report
"""

from __future__ import annotations

import argparse
import csv
import json
import logging
import math
import os
import shutil
import sys
import tempfile
import warnings
import zlib
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import yaml
from omegaconf import DictConfig, OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tqdm.auto import tqdm

from hyperrl.cli import OneLineArgumentParser, fail

__all__ = [
    "COLUMNS",
    "PAPER_RESULTS",
    "Run",
    "load_runs",
    "select_runs",
    "group_runs",
    "iqm_with_interval",
    "probability_of_improvement",
    "results_table",
    "COMPARISONS",
    "comparison_table",
    "format_markdown",
    "write_csv",
    "plot_curves",
    "main",
]

logger = logging.getLogger(__name__)

# The paper's ranking first, then this study's sensitivity rows and the SAC agents; unknown agents go last,
# alphabetically. The order also fixes each agent's colour in every figure.
AGENT_ORDER = [
    "hyperl",
    "td3_huber",
    "td3",
    "td3_2layers",
    "td3_nomu",
    "td3_hyperl_lr",
    "hyperl_ref_lr",
    "sac",
    "hyperl_sac",
    "hyperl_bf16",
    "hyperl_sac_bf16",
]
REFERENCE_AGENT = "hyperl"
PAPER_EPISODES = 2000
DEFAULT_REPS = 2000
DEFAULT_SEED = 0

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
]

# Agents tuned differently from the paper's comparison; the table says so next to their rows.
AGENT_NOTES = {
    "td3_hyperl_lr": "sensitivity row: td3 with hyperl's learning rates instead of Fujimoto's (see the lr column)",
    "hyperl_ref_lr": "sensitivity row: hyperl with the reference code's learning rates (see the lr column)",
}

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
]


@dataclass
class Run:
    """One training run read from its folder; ``finished`` when its ``summary.json`` exists."""

    path: Path
    env: str
    agent: str
    protocol: str
    seed: int
    warmup_episodes: int
    finished: bool
    episode: np.ndarray
    returns: np.ndarray
    state_cost: np.ndarray
    action_cost: np.ndarray
    eval_episode: np.ndarray
    eval_return: np.ndarray
    eval_state_cost: np.ndarray
    actor_lr: float | None = None
    critic_lr: float | None = None
    protocol_settings: dict = field(default_factory=dict)

    @property
    def training_score(self) -> float:
        """Mean return of the training episodes after the warm-up (paper, Tables 1–4 left)."""
        keep = self.episode > self.warmup_episodes
        return float(self.returns[keep].mean()) if keep.any() else math.nan

    @property
    def eval_score(self) -> float:
        """Mean over all evaluations of the evaluation return (paper, Tables 1–4 right)."""
        return float(self.eval_return.mean()) if self.eval_return.size else math.nan

    @property
    def final_eval_return(self) -> float:
        """The last evaluation's return: for a finished run, the one at the end of training."""
        return float(self.eval_return[-1]) if self.eval_return.size else math.nan

    @property
    def eval_action_cost(self) -> np.ndarray:
        # The env contract is reward = -state_cost - action_cost, so the action cost follows from the other two.
        return -self.eval_return - self.eval_state_cost


def _float(value: object) -> float:
    try:
        return float(value)  # type: ignore[arg-type]
    except (TypeError, ValueError):
        return math.nan


def _agent_label(cfg: DictConfig) -> str:
    """The agent's name, with the precision appended where it is not float32 (``hyperl_bf16``)."""
    precision = str(cfg.get("precision", "fp32"))
    return str(cfg.agent.name) + ("" if precision == "fp32" else f"_{precision}")


def _read_run(folder: Path) -> Run | None:
    metrics, config, summary_path = folder / "metrics.csv", folder / "config.yaml", folder / "summary.json"
    if not (metrics.exists() and config.exists()):
        return None
    cfg = OmegaConf.load(config)
    with open(metrics, newline="") as fh:
        # A study may be appending to this file right now: a torn last line has an unparseable episode.
        rows = [r for r in csv.DictReader(fh) if str(r.get("episode") or "").isdigit()]
    if not rows:
        return None
    summary = None
    if summary_path.exists():
        try:
            summary = json.loads(summary_path.read_text())
        except json.JSONDecodeError:
            logger.warning("unreadable %s, the run counts as unfinished", summary_path)

    def column(name: str) -> np.ndarray:
        return np.array([_float(r.get(name)) for r in rows])

    evaluations = (summary or {}).get("evaluations")
    if evaluations:  # full precision, and the evaluation state cost
        eval_episode = np.array([int(e["episode"]) for e in evaluations])
        eval_return = np.array([_float(e.get("eval_return_mean")) for e in evaluations])
        eval_state_cost = np.array([_float(e.get("eval_state_cost")) for e in evaluations])
    else:
        with_eval = [r for r in rows if r.get("eval_return_mean")]
        eval_episode = np.array([int(r["episode"]) for r in with_eval], dtype=int)
        eval_return = np.array([_float(r["eval_return_mean"]) for r in with_eval])
        eval_state_cost = np.full(len(with_eval), math.nan)
    protocol = OmegaConf.to_container(cfg.protocol, resolve=True) if "protocol" in cfg else {}
    return Run(
        path=folder,
        env=str(cfg.env.name),
        agent=_agent_label(cfg),
        protocol=str(cfg.protocol.name),
        seed=int(cfg.seed),
        warmup_episodes=int(cfg.protocol.warmup_episodes),
        finished=summary is not None,
        episode=np.array([int(r["episode"]) for r in rows]),
        returns=column("return"),
        state_cost=column("state_cost"),
        action_cost=column("action_cost"),
        eval_episode=eval_episode,
        eval_return=eval_return,
        eval_state_cost=eval_state_cost,
        actor_lr=_float(OmegaConf.select(cfg, "agent.actor_lr", default=None)),
        critic_lr=_float(OmegaConf.select(cfg, "agent.critic_lr", default=None)),
        protocol_settings=protocol,
    )


def load_runs(roots: Iterable[str | Path]) -> list[Run]:
    """Every run folder (one holding ``metrics.csv`` and ``config.yaml``) below ``roots``, finished or not.

    Example:
        >>> load_runs([Path(tempfile.mkdtemp())])
        []
    """
    runs = []
    for root in roots:
        root = Path(root)
        if not root.exists():
            raise FileNotFoundError(f"report: no such folder {root}")
        for metrics in sorted(root.rglob("metrics.csv")):
            run = _read_run(metrics.parent)
            if run is not None:
                runs.append(run)
    return runs


def _agent_key(agent: str) -> tuple[int, str]:
    return (AGENT_ORDER.index(agent) if agent in AGENT_ORDER else len(AGENT_ORDER), agent)


def group_runs(runs: Sequence[Run]) -> dict[tuple[str, str, str], list[Run]]:
    """Runs by ``(env, protocol, agent)`` (protocols never mix), in table order, each group by seed."""
    groups: dict[tuple[str, str, str], list[Run]] = defaultdict(list)
    for run in runs:
        groups[(run.env, run.protocol, run.agent)].append(run)
    ordered = sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], _agent_key(kv[0][2])))
    return {key: sorted(group, key=lambda r: (r.seed, str(r.path))) for key, group in ordered}


def select_runs(runs: Sequence[Run], include_unfinished: bool = False) -> tuple[list[Run], list[str]]:
    """The runs the statistics use, and one line for each kind of run left out (the report prints them).

    Unfinished runs (no ``summary.json``) are left out unless ``include_unfinished``. A seed present twice in one
    ``(env, protocol, agent)`` (the same run started again in another folder) counts once: the last folder by name,
    which for ``seed<k>_<time>`` folders is the newest.
    """
    notes = []
    unfinished = [r for r in runs if not r.finished]
    if unfinished and not include_unfinished:
        names = ", ".join(f"{r.env}/{r.agent}/{r.protocol}/seed{r.seed}" for r in unfinished)
        notes.append(f"{len(unfinished)} unfinished runs (no summary.json) left out: {names}")
        runs = [r for r in runs if r.finished]
    elif unfinished:
        notes.append(f"{len(unfinished)} unfinished runs included, with the evaluations they had reached")
    selected, duplicates = [], []
    for (env, protocol, agent), group in group_runs(runs).items():
        last_by_seed: dict[int, Run] = {}
        for run in sorted(group, key=lambda r: str(r.path)):
            if run.seed in last_by_seed:
                duplicates.append(last_by_seed[run.seed])
            last_by_seed[run.seed] = run
        kept = sorted(last_by_seed.values(), key=lambda r: r.seed)
        settings = {json.dumps(r.protocol_settings, sort_keys=True) for r in kept}
        if len(settings) > 1:
            notes.append(f"{env}/{agent}: runs of protocol {protocol} differ in their protocol settings")
        selected += kept
    if duplicates:
        names = ", ".join(str(r.path) for r in duplicates)
        notes.append(f"{len(duplicates)} repeated seeds left out (the last folder by name kept): {names}")
    return selected, notes


@contextmanager
def _seeded_bootstrap(seed: int, key: str) -> Iterator[np.random.RandomState]:
    """A RandomState for rliable, and numpy's global one seeded alike for the span of the call.

    One stream per row (``key``), so a row's interval depends on the seed and its own runs only. rliable 1.2.0's
    stratified bootstraps draw their indices from ``np.random.choice``, the global state, whatever
    ``random_state`` they are given (measured: two calls with one RandomState gave different intervals); the
    caller's global state is put back afterwards.
    """
    entropy = [seed, zlib.crc32(key.encode())]
    saved = np.random.get_state()
    np.random.seed(entropy)
    try:
        with warnings.catch_warnings():
            # arch deprecates the RandomState that rliable hands it; the stream it draws is the same.
            warnings.simplefilter("ignore", FutureWarning)
            yield np.random.RandomState(entropy)
    finally:
        np.random.set_state(saved)


def iqm_with_interval(
    scores: np.ndarray, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED, key: str = ""
) -> tuple[float, float, float]:
    """Interquartile mean of ``scores`` (one per seed) and its 95% stratified-bootstrap interval (rliable).

    Example:
        >>> iqm, low, high = iqm_with_interval(np.array([-120.0, -100.0, -90.0, -300.0, -110.0]), reps=200)
        >>> round(iqm, 2), low <= iqm <= high
        (-110.0, True)
    """
    from rliable import library, metrics

    scores = np.asarray(scores, dtype=float)
    scores = scores[~np.isnan(scores)]
    if not scores.size:
        return math.nan, math.nan, math.nan
    with _seeded_bootstrap(seed, key) as random_state:
        point, interval = library.get_interval_estimates(
            {"scores": scores[:, None]},
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
            random_state=random_state,
        )
    return float(point["scores"][0]), float(interval["scores"][0, 0]), float(interval["scores"][1, 0])


def probability_of_improvement(
    scores_x: np.ndarray, scores_y: np.ndarray, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED, key: str = ""
) -> tuple[float, float, float]:
    """P(X > Y) + P(X = Y) / 2 over the runs of X and Y (rliable), with a 95% stratified-bootstrap interval.

    Example:
        >>> p, low, high = probability_of_improvement(np.array([-1.0, -2.0]), np.array([-3.0, -1.5]), reps=200)
        >>> p, low <= p <= high
        (0.75, True)
    """
    from rliable import library, metrics

    x = np.asarray(scores_x, dtype=float)
    y = np.asarray(scores_y, dtype=float)
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if not (x.size and y.size):
        return math.nan, math.nan, math.nan
    with _seeded_bootstrap(seed, key) as random_state:
        point, interval = library.get_interval_estimates(
            {"pair": [x[:, None], y[:, None]]},
            lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=reps,
            random_state=random_state,
        )
    return float(point["pair"][0]), float(interval["pair"][0, 0]), float(interval["pair"][1, 0])


def _mean_std(values: np.ndarray) -> tuple[float, float]:
    values = values[~np.isnan(values)]
    # std over seeds with ddof=0, as numpy's default (the paper does not say which it used)
    return (float(values.mean()), float(values.std())) if values.size else (math.nan, math.nan)


def _single(values: Iterable[float | None]) -> float:
    distinct = {v for v in values if v is not None and not math.isnan(v)}
    return distinct.pop() if len(distinct) == 1 else math.nan


def results_table(
    runs: Sequence[Run], reference: str = REFERENCE_AGENT, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED
) -> list[dict[str, object]]:
    """One row per ``(env, protocol, agent)`` with the columns :data:`COLUMNS`, then the extra columns.

    The runs are taken as given (see :func:`select_runs`). ``p_improvement`` compares ``reference`` with the agent
    on the same env and protocol; it is NaN on the reference's own row or where the reference has no runs. The
    bootstrap is seeded by ``seed`` and the row, so the report is the same on every call.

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
        iqm, iqm_low, iqm_high = iqm_with_interval(final, reps=reps, seed=seed, key=key)
        p_improvement = p_low = p_high = math.nan
        reference_runs = groups.get((env, protocol, reference))
        if reference_runs and agent != reference:
            reference_final = np.array([r.final_eval_return for r in reference_runs])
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
                "final_iqm": iqm,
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
    seeded by ``seed`` and the row, as in :func:`results_table`.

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
                }
            )
    return table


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
            f"| {_interval(r['p_improvement'], r['p_improvement_low'], r['p_improvement_high'])} |"
        )
    return "\n".join(out)


def _budget(group: Sequence[Run]) -> int:
    """The training budget in episodes (the protocol's ``total_episodes``); batched envs may overshoot it a little."""
    budgets = {int(r.protocol_settings.get("total_episodes") or r.episode.max()) for r in group}
    return max(budgets)


def _fmt(value: float, digits: int = 2) -> str:
    return "—" if value is None or math.isnan(value) else f"{value:.{digits}f}"


def _fmt_lr(value: float) -> str:
    return "—" if math.isnan(value) else np.format_float_scientific(value, trim="-", exp_digits=1)


def _interval(point: float, low: float, high: float, digits: int = 2) -> str:
    return "—" if math.isnan(point) else f"{point:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def _pm(mean: float, std: float) -> str:
    return "—" if math.isnan(mean) else f"{mean:.2f} ± {std:.2f}"


def _best(rows: Sequence[dict[str, object]], column: str) -> float | None:
    return max((r[column] for r in rows if not math.isnan(r[column])), default=None)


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
                "final_iqm": _interval(r["final_iqm"], r["final_iqm_low"], r["final_iqm_high"]),
            }
            for column, text in cells.items():
                if best[column] is not None and r[column] == best[column]:
                    cells[column] = f"**{text}**"
            agent = f"{r['agent']} (sensitivity)" if r["agent"] in AGENT_NOTES else r["agent"]
            out.append(
                f"| {agent} | {r['seeds']} | {_fmt_lr(r['actor_lr'])} / {_fmt_lr(r['critic_lr'])} "
                f"| {cells['train_mean']} | {cells['eval_mean']} | {cells['final_iqm']} "
                f"| {_interval(r['p_improvement'], r['p_improvement_low'], r['p_improvement_high'])} "
                f"| {_pm(r['paper_train_mean'], r['paper_train_std'])} "
                f"| {_pm(r['paper_eval_mean'], r['paper_eval_std'])} |"
            )
        out.append("")
        out += [f"- `{r['agent']}`: {AGENT_NOTES[r['agent']]}." for r in rows if r["agent"] in AGENT_NOTES]
        if any(r["agent"] in AGENT_NOTES for r in rows):
            out.append("")
    return "\n".join(out)


def write_csv(
    table: Sequence[dict[str, object]], path: str | Path, columns: Sequence[str] = COLUMNS + EXTRA_COLUMNS
) -> Path:
    """The table as CSV (:data:`COLUMNS`, then the extra columns, by default); empty cells where a value is missing."""
    path = Path(path)
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, columns)
        writer.writeheader()
        for row in table:
            writer.writerow(
                {
                    k: "" if isinstance(v, float) and math.isnan(v) else v
                    for k, v in row.items()
                    if k in writer.fieldnames
                }
            )
    return path


def _moving_average(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes; the first ones average what there is so far."""
    if window <= 1 or not y.size:
        return y
    total = np.concatenate([[0.0], np.cumsum(y)])
    index = np.arange(1, y.size + 1)
    start = np.maximum(index - window, 0)
    return (total[index] - total[start]) / (index - start)


def _common_grid(series: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Curves of several seeds on the evaluation episodes they share a span of, by linear interpolation.

    Runs on batched envs evaluate after the batch that crosses each multiple of ``eval_every``, so seeds need not
    evaluate at the same episodes.
    """
    lo = max(x[0] for x, _ in series)
    hi = min(x[-1] for x, _ in series)
    grid = np.unique(np.concatenate([x for x, _ in series]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    return grid, np.stack([np.interp(grid, x, y) for x, y in series])


def agent_colors(agents: Iterable[str]) -> dict[str, object]:
    """One colour per agent, the same in every figure: the agent order first, other agents after, by name."""
    import matplotlib

    ordered = sorted(set(agents) | set(AGENT_ORDER), key=_agent_key)
    palette = matplotlib.colormaps["tab10" if len(ordered) <= 10 else "tab20"]
    return {agent: palette(i % palette.N) for i, agent in enumerate(ordered)}


def _band(ax, x: np.ndarray, ys: np.ndarray, color: object, label: str, linestyle: str) -> None:
    ax.plot(x, ys.mean(0), color=color, label=label, linestyle=linestyle)
    ax.fill_between(x, ys.min(0), ys.max(0), color=color, alpha=0.2, linewidth=0)


def plot_curves(runs: Sequence[Run], out_dir: str | Path, smooth: int = 20) -> list[Path]:
    """Learning curves per (env, protocol), as in the paper's Figures 2/4/6/8: mean over seeds, min–max band.

    Top row: training return, state cost and action cost per episode (trailing mean over ``smooth`` episodes).
    Bottom row: the same at each evaluation. Returns go on a symlog axis when agents differ by orders of magnitude.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = group_runs(runs)
    colors = agent_colors(agent for _, _, agent in groups)
    panels = {
        (env, protocol): {a: g for (e, p, a), g in groups.items() if (e, p) == (env, protocol)}
        for env, protocol, _ in groups
    }
    paths = []
    for (env, protocol), agents in panels.items():
        fig, axes = plt.subplots(2, 3, figsize=(15, 7.5), constrained_layout=True, sharex=True)
        for agent, group in agents.items():
            style = dict(color=colors[agent], label=f"{agent} ({len(group)})")
            style["linestyle"] = "--" if agent in AGENT_NOTES else "-"
            n = min(r.episode.size for r in group)
            for ax, name in zip(axes[0], ("returns", "state_cost", "action_cost"), strict=True):
                ys = np.stack([_moving_average(getattr(r, name)[:n], smooth) for r in group])
                if np.isfinite(ys).all():
                    _band(ax, group[0].episode[:n], ys, **style)
            for ax, name in zip(axes[1], ("eval_return", "eval_state_cost", "eval_action_cost"), strict=True):
                series = [(r.eval_episode, getattr(r, name)) for r in group]
                series = [(x, y) for x, y in series if x.size and np.isfinite(y).all()]
                if series:
                    grid, ys = _common_grid(series)
                    if grid.size:
                        _band(ax, grid, ys, **style)
        titles = [
            [f"training return (trailing mean of {smooth})", "training state cost", "training action cost"],
            ["evaluation return", "evaluation state cost", "evaluation action cost"],
        ]
        for row, ax_row in enumerate(axes):
            for col, ax in enumerate(ax_row):
                ax.set_title(titles[row][col], fontsize=10)
                if not ax.lines:
                    continue
                if col == 0:
                    values = np.abs(np.concatenate([line.get_ydata() for line in ax.lines]))
                    values = values[values > 0]
                    if values.size and values.max() > 20 * np.median(values):
                        ax.set_yscale("symlog", linthresh=1.0)
                else:
                    ax.set_yscale("log")
            ax_row[0].set_ylabel("return" if row == 0 else "mean evaluation return")
        for ax in axes[1]:
            ax.set_xlabel("training episode")
        warmup = max(r.warmup_episodes for group in agents.values() for r in group)
        for ax in axes[0]:
            ax.axvline(warmup, color="grey", linestyle=":", linewidth=1)  # the random-action warm-up ends here
        legend = {}
        for ax in axes.flat:
            legend.update(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
        fig.legend(legend.values(), legend.keys(), loc="outside right upper", fontsize=9, title="agent (seeds)")
        fig.suptitle(f"{env}, protocol {protocol}: mean over seeds, band from min to max")
        path = out_dir / f"curves_{env}_{protocol}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths


def _int_at_least(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def _check_out(out: Path) -> None:
    """Fail before any work if ``out`` cannot become the output folder."""
    if out.exists() and not out.is_dir():
        fail(f"report: --out {out} is a file, not a folder")
    existing = next(p for p in (out, *out.parents) if p.exists())
    if not existing.is_dir():
        fail(f"report: --out {out}: {existing} is a file, not a folder")
    try:  # a real probe: permissions alone do not tell (read-only mounts, /proc)
        os.rmdir(tempfile.mkdtemp(prefix=".report-probe-", dir=existing))
    except OSError as err:
        fail(f"report: --out {out}: cannot write in {existing} ({err.strerror})")


def main(argv: Sequence[str] | None = None) -> int:
    parser = OneLineArgumentParser(prog="python -m hyperrl.report", description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", help="folders to search for run folders (runs/, multirun/)")
    parser.add_argument("--out", default="report", help="output folder for results.md, results.csv and figures")
    parser.add_argument(
        "--smooth", type=_int_at_least(1), default=20, help="moving-average window of the training curves"
    )
    parser.add_argument(
        "--include-unfinished", action="store_true", help="also report runs without summary.json (left out by default)"
    )
    parser.add_argument(
        "--reps", type=_int_at_least(1), default=DEFAULT_REPS, help="bootstrap resamples of the intervals"
    )
    parser.add_argument("--seed", type=_int_at_least(0), default=DEFAULT_SEED, help="seed of the bootstrap")
    args = parser.parse_args(argv)
    for root in args.roots:
        if not Path(root).is_dir():
            fail(f"report: {root} is not a folder" if Path(root).exists() else f"report: no such folder {root}")
    _check_out(Path(args.out))
    try:
        all_runs = load_runs(args.roots)
    except (OSError, ValueError, KeyError, AttributeError, OmegaConfBaseException, yaml.YAMLError) as err:
        fail(f"report: cannot read the run folders under {' '.join(args.roots)} ({type(err).__name__}: {err})")
    if not all_runs:
        fail(f"report: no run folders (with metrics.csv and config.yaml) under {' '.join(args.roots)}")
    runs, notes = select_runs(all_runs, include_unfinished=args.include_unfinished)
    if not runs:
        fail(
            f"report: no finished runs (with summary.json) under {' '.join(args.roots)}: "
            f"{len(all_runs)} unfinished; --include-unfinished reports them"
        )
    table = results_table(runs, reps=args.reps, seed=args.seed)
    comparisons = comparison_table(runs, table, reps=args.reps, seed=args.seed)
    markdown = format_markdown(table, notes, reps=args.reps, seed=args.seed)
    if comparisons:
        markdown += "\n\n" + format_comparisons(comparisons)
    out = Path(args.out)
    try:
        written = _write_report(out, runs, table, comparisons, markdown, args.smooth)
    except OSError as err:  # no space, a file-size limit, no permission: one line, and no half of the files
        fail(f"report: cannot write {err.filename or out}: [Errno {err.errno}] {err.strerror}")
    sys.stdout.write(markdown + "\n")
    left_out = len(all_runs) - len(runs)
    sys.stdout.write(f"{len(runs)} runs ({left_out} left out) -> {', '.join(str(p) for p in written)}\n")
    return 0


def _write_report(out: Path, runs, table, comparisons, markdown: str, smooth: int) -> list[Path]:
    out.parent.mkdir(parents=True, exist_ok=True)
    # Everything goes to a scratch folder first, so an interrupted report never leaves half of its files.
    scratch = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    try:
        (scratch / "results.md").write_text(markdown + "\n")
        write_csv(table, scratch / "results.csv")
        if comparisons:
            write_csv(comparisons, scratch / "comparisons.csv", COMPARISON_COLUMNS)
        plot_curves(runs, scratch, smooth=smooth)
        out.mkdir(exist_ok=True)
        written = []
        for path in sorted(scratch.iterdir()):
            os.replace(path, out / path.name)
            written.append(out / path.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return written


if __name__ == "__main__":
    raise SystemExit(main())

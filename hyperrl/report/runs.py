"""Run folders: reading them into :class:`Run` records, choosing the ones a report uses, grouping them.

A run folder holds ``config.yaml``, ``metrics.csv`` and, once finished, ``summary.json`` (what the trainer writes);
nothing else of the package is imported.
"""

from __future__ import annotations

import csv
import json
import logging
import math
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

from hyperrl.common.run_folder import agent_label

__all__ = [
    "AGENT_ORDER",
    "AGENT_NOTES",
    "Run",
    "load_runs",
    "select_runs",
    "group_runs",
    "agent_sort_key",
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
]


# Agents tuned differently from the paper's comparison; the table says so next to their rows.
AGENT_NOTES = {
    "td3_hyperl_lr": "sensitivity row: td3 with hyperl's learning rates instead of Fujimoto's (see the lr column)",
    "hyperl_ref_lr": "sensitivity row: hyperl with the reference code's learning rates (see the lr column)",
}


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
        agent=agent_label(cfg),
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
        >>> import tempfile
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


def agent_sort_key(agent: str) -> tuple[int, str]:
    """Where ``agent`` goes in tables and legends: :data:`AGENT_ORDER` first, other agents after, by name.

    Example:
        >>> sorted(["zeta", "td3", "hyperl", "alpha"], key=agent_sort_key)
        ['hyperl', 'td3', 'alpha', 'zeta']
    """
    return (AGENT_ORDER.index(agent) if agent in AGENT_ORDER else len(AGENT_ORDER), agent)


def group_runs(runs: Sequence[Run]) -> dict[tuple[str, str, str], list[Run]]:
    """Runs by ``(env, protocol, agent)`` (protocols never mix), in table order, each group by seed."""
    groups: dict[tuple[str, str, str], list[Run]] = defaultdict(list)
    for run in runs:
        groups[(run.env, run.protocol, run.agent)].append(run)
    ordered = sorted(groups.items(), key=lambda kv: (kv[0][0], kv[0][1], agent_sort_key(kv[0][2])))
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

"""The unknown-mu study's tables from ``robustness.csv``: ``python summarize.py DIR [DIR ...] > summary.md``.

Each DIR holds one env's ``robustness.csv`` (``python -m hyperrl.estimation robustness``). A run's score under
a source is its mean return over the episodes with mu inside (or outside) the training range; an agent's
score is the interquartile mean over its seeds with rliable's 95% stratified-bootstrap interval
(:func:`hyperrl.report.statistics.iqm_with_interval`). Three tables per env:

1. every agent under every source, inside and outside the training range;
2. how much of each mu-reading agent's lead over td3_nomu (which never reads mu) survives each source:
   ``(IQM_source - IQM_td3_nomu) / (IQM_true - IQM_td3_nomu)`` (1: all of it, 0: none, < 0: worse than td3_nomu;
   "—" where the agent has no lead with the true mu);
3. UP-OSI's question: outside the range, does a policy do better with estimated mu than with the true one?
   The paired difference ``score_estimated - score_true`` per seed (mean over seeds, and seeds where > 0);
4. graceful degradation: each seed's drop ``score_noisy - score_true``, and the probability that hyperl's drop
   is smaller than another agent's (rliable's probability of improvement on the drops, 95% interval).
"""

from __future__ import annotations

import csv
import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from hyperrl.report.statistics import iqm_with_interval, probability_of_improvement

REFERENCE = "td3_nomu"


def load(path: Path) -> tuple[str, dict]:
    scores: dict = defaultdict(dict)  # (agent, source, inside) -> {seed: score}
    env = ""
    with open(path / "robustness.csv", newline="") as fh:
        for row in csv.DictReader(fh):
            env = row["env"]
            scores[(row["agent"], row["params_source"], row["in_training_range"] == "True")][int(row["seed"])] = float(
                row["return_mean"]
            )
    return env, scores


def source_order(source: str) -> tuple:
    kind, _, value = source.partition(":")
    rank = {"true": 0, "noisy": 1, "nominal": 2, "sysid": 3, "learned": 4}.get(kind, 5)
    return (rank, float(value) if kind == "noisy" else 0.0)


def short(source: str) -> str:
    return "learned" if source.startswith("learned:") else source


def iqm(scores: dict, key) -> tuple[float, float, float, int]:
    values = np.array(list(scores.get(key, {}).values()))
    return (*iqm_with_interval(values, key="-".join(map(str, key))), len(values))


def tables(env: str, scores: dict) -> str:
    agents = sorted({a for a, _, _ in scores}, key=lambda a: (a == REFERENCE, a))
    sources = sorted({s for _, s, _ in scores}, key=source_order)
    out = [f"## {env}", "", "### 1. Return under each source of mu (IQM over seeds [95% CI], seeds)", ""]
    for inside in (True, False):
        out += [f"mu {'inside' if inside else 'outside'} the training range:", ""]
        out += ["| agent | seeds | " + " | ".join(short(s) for s in sources) + " |"]
        out += ["| --- | ---: | " + " | ".join("---:" for _ in sources) + " |"]
        for agent in agents:
            cells, seeds = [], 0
            for source in sources:
                point, low, high, n = iqm(scores, (agent, source, inside))
                seeds = max(seeds, n)
                cells.append("" if n == 0 else f"{point:.1f} [{low:.1f}, {high:.1f}]")
            out.append(f"| {agent} | {seeds} | " + " | ".join(cells) + " |")
        out.append("")
    out += ["### 2. Share of the lead over td3_nomu (true mu) that survives each source", ""]
    out += ["| agent | where | lead with true mu | " + " | ".join(short(s) for s in sources[1:]) + " |"]
    out += ["| --- | --- | ---: | " + " | ".join("---:" for _ in sources[1:]) + " |"]
    for agent in agents:
        if agent == REFERENCE:
            continue
        for inside in (True, False):
            reference = iqm(scores, (REFERENCE, "true", inside))[0]
            lead = iqm(scores, (agent, "true", inside))[0] - reference
            cells = []
            for source in sources[1:]:
                point, *_, n = iqm(scores, (agent, source, inside))
                # no lead (the agent is behind td3_nomu with the true mu): no share to speak of
                cells.append("" if n == 0 else "—" if lead <= 0 else f"{(point - reference) / lead:.2f}")
            where = "inside" if inside else "outside"
            out.append(f"| {agent} | {where} | {lead:.1f} | " + " | ".join(cells) + " |")
    out += ["", "### 3. Outside the range: estimated mu against the true mu (paired by seed)", ""]
    estimated = [s for s in sources if s == "sysid" or s.startswith("learned:") or s == "nominal"]
    out += ["| agent | " + " | ".join(f"{short(s)} - true (mean), seeds > 0" for s in estimated) + " |"]
    out += ["| --- | " + " | ".join("---:" for _ in estimated) + " |"]
    for agent in agents:
        if agent == REFERENCE:
            continue
        cells = []
        true = scores.get((agent, "true", False), {})
        for source in estimated:
            other = scores.get((agent, source, False), {})
            diff = np.array([other[k] - true[k] for k in sorted(set(true) & set(other))])
            cells.append("" if not diff.size else f"{diff.mean():+.1f}, {int((diff > 0).sum())}/{diff.size}")
        out.append(f"| {agent} | " + " | ".join(cells) + " |")
    out += ["", "### 4. Drop under noisy mu (noisy - true, mean over seeds) and P(hyperl drops less) [95% CI]", ""]
    noisy = [s for s in sources if s.startswith("noisy:")]
    out += ["| agent | where | " + " | ".join(noisy) + " |"]
    out += ["| --- | --- | " + " | ".join("---:" for _ in noisy) + " |"]
    for agent in agents:
        if agent == REFERENCE:
            continue
        for inside in (True, False):
            cells = []
            for source in noisy:
                drop = _drop(scores, agent, source, inside)
                cell = "" if not drop.size else f"{drop.mean():+.1f}"
                if agent != "hyperl" and drop.size > 1:
                    p, low, high = probability_of_improvement(
                        _drop(scores, "hyperl", source, inside), drop, key=f"{agent}-{source}-{inside}"
                    )
                    cell += f", P = {p:.2f} [{low:.2f}, {high:.2f}]"
                cells.append(cell)
            out.append(f"| {agent} | {'inside' if inside else 'outside'} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def _drop(scores: dict, agent: str, source: str, inside: bool) -> np.ndarray:
    true, other = scores.get((agent, "true", inside), {}), scores.get((agent, source, inside), {})
    return np.array([other[k] - true[k] for k in sorted(set(true) & set(other))])


def main(argv: list[str]) -> int:
    if not argv:
        print("usage: python summarize.py DIR [DIR ...]", file=sys.stderr)
        return 2
    print("# Unknown-mu study: summary tables (generated by summarize.py from robustness.csv)\n")
    for folder in argv:
        print(tables(*load(Path(folder))))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))

"""The HalfCheetah table of the gym study's README: ``python docs/results/cpu-quick/gym/cheetah_table.py``.

Reads the finished runs' ``summary.json`` (``runs/cheetah_param/<agent>/seed<N>``) and the SB3 peer rows
(``sb3/sb3_peer.csv``, from ``benchmarks/sb3_peer.py --env cheetah_param --study gym_cheetah``), and prints one
markdown row per agent: the final evaluation's IQM with rliable's 95% interval (none from fewer than 3 seeds),
P(hyperl > agent), P(td3 > agent) and P(td3_nomu > agent) with theirs, each seed's final return, and the updates
and seconds of a run.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from hyperrl.report.statistics import MIN_SEEDS, iqm_with_interval, probability_of_improvement

HERE = Path(__file__).resolve().parent


def scores() -> dict[str, dict]:
    """Per agent: final returns by seed, updates and seconds per run."""
    table: dict[str, dict] = defaultdict(lambda: {"final": {}, "updates": set(), "seconds": []})
    for path in sorted((HERE / "runs" / "cheetah_param").glob("*/seed*/summary.json")):
        summary = json.loads(path.read_text())
        row = table[summary["agent"]]
        row["final"][summary["seed"]] = summary["final_eval_return"]
        row["updates"].add(summary["updates"])
        row["seconds"].append(summary["seconds"])
    peers = HERE / "sb3" / "sb3_peer.csv"
    if peers.exists():
        with open(peers, newline="") as fh:
            for r in csv.DictReader(fh):
                row = table[f"SB3 {r['agent'].removeprefix('sb3_')}"]
                row["final"][int(r["seed"])] = float(r["final_eval_return"])
                row["updates"].add(int(r["updates"]))
                row["seconds"].append(float(r["seconds"]))
    return table


def interval(values: np.ndarray) -> str:
    if len(values) < MIN_SEEDS:
        return "— (fewer than 3 seeds)"
    iqm, low, high = iqm_with_interval(values)
    return f"{iqm:,.0f} [{low:,.0f}, {high:,.0f}]"


def probability(x: np.ndarray, y: np.ndarray) -> str:
    if len(x) < MIN_SEEDS or len(y) < MIN_SEEDS:
        return "—"
    p, low, high = probability_of_improvement(x, y)
    return f"{p:.2f} [{low:.2f}, {high:.2f}]"


def main() -> None:
    table = scores()
    finals = {agent: np.array([row["final"][s] for s in sorted(row["final"])]) for agent, row in table.items()}
    leaders = ("hyperl", "td3", "td3_nomu")  # SB3's TD3 sees the observation only, as td3_nomu does
    print("| agent | seeds | final IQM [95% CI] | " + " | ".join(f"P({x} > agent)" for x in leaders)
          + " | final returns by seed | updates per run | seconds per run |")  # fmt: skip
    print("|---|---:|---|" + "---|" * len(leaders) + "---|---:|---:|")
    for agent, row in table.items():
        seeds = sorted(row["final"])
        returns = ", ".join(f"{row['final'][s]:,.1f}" for s in seeds)
        updates = ", ".join(f"{u:,}" for u in sorted(row["updates"]))
        seconds = f"{min(row['seconds']):,.0f}–{max(row['seconds']):,.0f}"
        ps = " | ".join("—" if agent == x else probability(finals.get(x, np.array([])), finals[agent]) for x in leaders)
        print(f"| {agent} | {len(seeds)} | {interval(finals[agent])} | {ps} | {returns} | {updates} | {seconds} |")
    assert all(math.isfinite(v) for f in finals.values() for v in f)


if __name__ == "__main__":
    main()

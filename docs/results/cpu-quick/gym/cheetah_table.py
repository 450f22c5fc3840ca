"""The HalfCheetah table of the gym study's README: ``python docs/results/cpu-quick/gym/cheetah_table.py``.

Reads the finished runs' ``summary.json`` at both budgets (``runs/cheetah_param/<agent>/seed<N>``, 0.25 updates
per frame, and ``runs-1upf/cheetah_param/...``, 1 update per frame) and the SB3 peer rows (``sb3/sb3_peer.csv``,
from ``benchmarks/sb3_peer.py --env cheetah_param --study gym_cheetah``, 0.25), and prints one markdown table per
budget, a row per agent: the final evaluation's IQM with rliable's 95% interval (none from fewer than 3 seeds),
P(x > agent) for x in hyperl, hyperl_nomu, td3 and td3_nomu with theirs, each seed's final return, and the updates
and seconds of a run. It also draws ``curves_cheetah_param_budgets.png``: each agent's evaluation return against
frames, every seed, both budgets in one panel.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import numpy as np

from hyperrl.common.files import save_figure
from hyperrl.report.statistics import improvement_text, iqm_text

HERE = Path(__file__).resolve().parent


BUDGETS = {"runs": "0.25 updates per frame", "runs-1upf": "1 update per frame"}  # runs folder: its budget


def scores(runs: str) -> dict[str, dict]:
    """Per agent: final returns by seed, updates and seconds per run (with SB3's rows at the 0.25 budget)."""
    table: dict[str, dict] = defaultdict(lambda: {"final": {}, "updates": set(), "seconds": []})
    for path in sorted((HERE / runs / "cheetah_param").glob("*/seed*/summary.json")):
        summary = json.loads(path.read_text())
        row = table[summary["agent"]]
        row["final"][summary["seed"]] = summary["final_eval_return"]
        row["updates"].add(summary["updates"])
        row["seconds"].append(summary["seconds"])
    peers = HERE / "sb3" / "sb3_peer.csv"
    if runs == "runs" and peers.exists():
        with open(peers, newline="") as fh:
            for r in csv.DictReader(fh):
                row = table[f"SB3 {r['agent'].removeprefix('sb3_')}"]
                row["final"][int(r["seed"])] = float(r["final_eval_return"])
                row["updates"].add(int(r["updates"]))
                row["seconds"].append(float(r["seconds"]))
    return table


def print_table(table: dict[str, dict]) -> None:
    finals = {agent: np.array([row["final"][s] for s in sorted(row["final"])]) for agent, row in table.items()}
    leaders = ("hyperl", "hyperl_nomu", "td3", "td3_nomu")
    print("| agent | seeds | final IQM [95% CI] | " + " | ".join(f"P({x} > agent)" for x in leaders)
          + " | final returns by seed | updates per run | seconds per run |")  # fmt: skip
    print("|---|---:|---|" + "---|" * len(leaders) + "---|---:|---:|")
    for agent, row in table.items():
        seeds = sorted(row["final"])
        returns = ", ".join(f"{row['final'][s]:,.1f}" for s in seeds)
        updates = ", ".join(f"{u:,}" for u in sorted(row["updates"]))
        seconds = f"{min(row['seconds']):,.0f}–{max(row['seconds']):,.0f}"
        ps = " | ".join("—" if agent == x else improvement_text(finals.get(x, []), finals[agent]) for x in leaders)
        final = iqm_text(finals[agent], spec=",.0f")
        print(f"| {agent} | {len(seeds)} | {final} | {ps} | {returns} | {updates} | {seconds} |")
    assert all(math.isfinite(v) for f in finals.values() for v in f)


def evaluations(runs: str) -> dict[str, list[tuple[np.ndarray, np.ndarray]]]:
    """Per agent, per finished seed: the frames and the evaluation returns of ``metrics.csv``'s evaluated rows."""
    curves: dict[str, list] = defaultdict(list)
    for path in sorted((HERE / runs / "cheetah_param").glob("*/seed*/summary.json")):
        with open(path.with_name("metrics.csv"), newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r["eval_return_mean"]]
        frames = np.array([int(r["frames"]) for r in rows])
        curves[path.parent.parent.name].append((frames, np.array([float(r["eval_return_mean"]) for r in rows])))
    return curves


def plot_budgets(path: Path) -> None:
    """One panel per agent: every seed's evaluation curve, 0.25 updates per frame solid, 1 update per frame dashed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    by_budget = {budget: evaluations(runs) for runs, budget in BUDGETS.items()}
    agents = sorted({agent for curves in by_budget.values() for agent in curves})
    fig, axes = plt.subplots(1, len(agents), figsize=(3.6 * len(agents), 3.2), sharey=True, squeeze=False)
    for ax, agent in zip(axes[0], agents, strict=True):
        for (budget, curves), style in zip(by_budget.items(), ("-", "--"), strict=True):
            for i, (frames, returns) in enumerate(curves.get(agent, [])):
                ax.plot(frames / 1e3, returns, style, color=f"C{i}", label=budget if i == 0 else None, alpha=0.8)
        ax.set(title=agent, xlabel="frames (thousands)")
        ax.legend(fontsize=7)
    axes[0, 0].set_ylabel("evaluation return (100 episodes)")
    fig.suptitle("cheetah_param: each seed at 0.25 (solid) and 1 (dashed) updates per frame", fontsize=9)
    fig.tight_layout()
    save_figure(fig, path)


def main() -> None:
    for runs, budget in BUDGETS.items():
        if table := scores(runs):
            print(f"\n{budget} ({runs}/):\n")
            print_table(table)
    plot_budgets(HERE / "curves_cheetah_param_budgets.png")


if __name__ == "__main__":
    main()

"""The SHAC study's tables and figures: ``python docs/results/cpu-quick/shac/summarize.py``.

Reads the study's runs (``runs/<env>/<agent>/seed<N>``) beside the committed replay-buffer runs of the same task
(``../runs/`` for gyre_param and ks_param, ``../reaction-diffusion/runs/`` for the example), and writes here:

- ``curves_<env>.png``: the evaluation return against env frames and against wall seconds, median over seeds
  with the range of the seeds shaded;
- ``final.csv`` and ``final.md``: per (task, agent) the seeds, the final evaluation's IQM with rliable's 95%
  interval, the frames and seconds a run took (median), and P(hyperl_shac > agent) with its interval;
- ``mpc_gap.md``: the cost ratio to MPC on the 32 shared instances of ``optimal-control/`` (this study's runs and
  MPC from ``optimal-control/<env>/oc_gap.csv``, the committed agents from ``../optimal-control/<env>/``), and
  the example's gap to LQR in and out of its range (``lqr-gap/gap_summary.csv`` and ``../reaction-diffusion/gap/``);
- ``robustness.md``: the mean return with the true mu, the nominal mu and noisy:0.5, this study's runs
  (``robustness/<env>/robustness.csv``) beside the committed ones (``../unknown-mu/<env>/robustness.csv``).

A table whose input files are missing is left out, with a line saying which.
"""

from __future__ import annotations

import csv
import json
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib.ticker import NullFormatter  # noqa: E402

from hyperrl.report.statistics import MIN_SEEDS, improvement_text, iqm_with_interval  # noqa: E402

HERE = Path(__file__).resolve().parent
QUICK = HERE.parent
TASKS = {  # the study's task -> the folder of the committed replay-buffer runs it is compared with
    "gyre_param": QUICK / "runs" / "gyre_param",
    "ks_param": QUICK / "runs" / "ks_param",
    "reaction_diffusion": QUICK / "reaction-diffusion" / "runs" / "reaction_diffusion",
}
REFERENCES = ("hyperl", "hyperl_sac", "sac", "td3")
OURS = ("hyperl_shac", "shac")
COLORS = {"hyperl_shac": "C3", "shac": "C1", "hyperl": "C0", "hyperl_sac": "C2", "sac": "C4", "td3": "C5"}


def read_runs(folder: Path) -> dict[str, list[dict]]:
    """Finished runs below ``folder`` by agent: seed, summary and the evaluation rows of ``metrics.csv``."""
    runs: dict[str, list[dict]] = defaultdict(list)
    for summary_path in sorted(folder.glob("*/seed*/summary.json")):
        summary = json.loads(summary_path.read_text())
        with open(summary_path.parent / "metrics.csv", newline="") as fh:
            evals = [r for r in csv.DictReader(fh) if r["eval_return_mean"]]
        curve = np.array([[float(r["frames"]), float(r["seconds"]), float(r["eval_return_mean"])] for r in evals])
        runs[summary_path.parent.parent.name].append({"seed": summary["seed"], "summary": summary, "curve": curve})
    return runs


def task_runs(env: str) -> dict[str, list[dict]]:
    ours = read_runs(HERE / "runs" / env)
    theirs = read_runs(TASKS[env])
    return {a: ours[a] for a in OURS if ours.get(a)} | {a: theirs[a] for a in REFERENCES if theirs.get(a)}


def plot_curves(env: str, runs: dict[str, list[dict]]) -> None:
    fig, axes = plt.subplots(1, 2, figsize=(10, 3.8), sharey=True)
    for agent, seeds in runs.items():
        for ax, column, label in ((axes[0], 0, "env frames"), (axes[1], 1, "wall seconds")):
            # each seed's curve on a common grid of its x (frames or seconds), up to the shortest run
            end = min(s["curve"][-1, column] for s in seeds)
            grid = np.geomspace(max(min(s["curve"][0, column] for s in seeds), 1.0), end, 40)
            ys = np.array([np.interp(grid, s["curve"][:, column], s["curve"][:, 2]) for s in seeds])
            ax.plot(grid, np.median(ys, 0), color=COLORS[agent], label=f"{agent} ({len(seeds)})")
            ax.fill_between(grid, ys.min(0), ys.max(0), color=COLORS[agent], alpha=0.15)
            ax.set_xscale("log")
            ax.xaxis.set_minor_formatter(NullFormatter())
            ax.set_xlabel(label)
    axes[0].set_ylabel("evaluation return (100 episodes)")
    if env == "ks_param":
        axes[0].set_ylim(-2000, 0)
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{env}: median over seeds, range shaded (seconds: each study on its own machine, final.md)")
    fig.tight_layout()
    fig.savefig(HERE / f"curves_{env}.png", dpi=110)
    plt.close(fig)


def final_rows(env: str, runs: dict[str, list[dict]]) -> list[dict]:
    finals = {a: np.array([s["summary"]["final_eval_return"] for s in seeds]) for a, seeds in runs.items()}
    rows = []
    for agent, seeds in runs.items():
        scores = finals[agent]
        iqm, low, high = iqm_with_interval(scores, key=f"{env}/{agent}") if scores.size >= MIN_SEEDS else (
            float(np.mean(scores)), math.nan, math.nan)  # fmt: skip
        p = "—"
        if agent != "hyperl_shac" and "hyperl_shac" in finals:
            p = improvement_text(finals["hyperl_shac"], scores, key=f"{env}/hyperl_shac>{agent}")
        rows.append({
            "env": env, "agent": agent, "seeds": scores.size, "final_iqm": round(iqm, 2),
            "ci_low": round(low, 2), "ci_high": round(high, 2),
            "frames": int(np.median([s["summary"]["frames"] for s in seeds])),
            "seconds": round(float(np.median([s["summary"]["seconds"] for s in seeds])), 1),
            "machine": (seeds[0]["summary"].get("machine") or {}).get("cpu", "not recorded"),
            "P(hyperl_shac > agent)": p,
        })  # fmt: skip
    return rows


def write_final(rows: list[dict]) -> None:
    with open(HERE / "final.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    lines = ["| task | agent | seeds | final IQM [95% CI] | frames | seconds | machine | P(hyperl_shac > agent) |",
             "|---|---|---:|---|---:|---:|---|---|"]  # fmt: skip
    for r in rows:
        ci = "" if math.isnan(r["ci_low"]) else f" [{r['ci_low']:.1f}, {r['ci_high']:.1f}]"
        lines.append(f"| {r['env']} | {r['agent']} | {r['seeds']} | {r['final_iqm']:.1f}{ci} | {r['frames']:,} | "
                     f"{r['seconds']:.0f} | {r['machine']} | {r['P(hyperl_shac > agent)']} |")  # fmt: skip
    (HERE / "final.md").write_text("\n".join(lines) + "\n")


def read_csv(path: Path) -> list[dict]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def mpc_gap_lines() -> list[str]:
    lines = ["| task | agent | seeds | return (mean ± std over seeds) | MPC | cost / MPC's (mean ± std) |",
             "|---|---|---:|---:|---:|---:|"]  # fmt: skip
    for env in ("gyre_param", "ks_param"):
        ours_path = HERE / "optimal-control" / env / "oc_gap.csv"
        theirs_path = QUICK / "optimal-control" / env / "oc_gap.csv"
        if not ours_path.exists():
            lines.append(f"| {env} | (no {ours_path.relative_to(HERE)} yet) | | | | |")
            continue
        ours, theirs = read_csv(ours_path), read_csv(theirs_path)
        mpc = next(float(r["return_mean"]) for r in ours if r["agent"] == "mpc")
        rows = [r for r in ours if r["agent"] in OURS] + [r for r in theirs if r["agent"] in ("hyperl", "hyperl_sac")]
        by_agent: dict[str, list[float]] = defaultdict(list)
        for r in rows:
            by_agent[r["agent"]].append(float(r["return_mean"]))
        for agent, returns in by_agent.items():
            ratio = np.array(returns) / mpc
            lines.append(f"| {env} | {agent} | {len(returns)} | {np.mean(returns):.1f} ± {np.std(returns):.1f} | "
                         f"{mpc:.1f} | {ratio.mean():.2f} ± {ratio.std():.2f} |")  # fmt: skip
    lines += ["", "| example | agent | seeds | cells | gap (1 = LQR) | cost / LQR's |", "|---|---|---:|---|---:|---:|"]
    for path in (HERE / "lqr-gap" / "gap_summary.csv", QUICK / "reaction-diffusion" / "gap" / "gap_summary.csv"):
        if path.exists():
            for r in read_csv(path):
                lines.append(f"| reaction_diffusion | {r['agent']} | {r['seeds']} | {r['cells']} | "
                             f"{float(r['gap_mean']):.3f} | {float(r['cost_ratio_mean']):.2f} |")  # fmt: skip
    return lines


def robustness_lines() -> list[str]:
    lines = ["| task | agent | seeds | true | nominal | noisy:0.5 |", "|---|---|---:|---:|---:|---:|"]
    for env in ("gyre_param", "ks_param"):
        rows = []
        for path, agents in ((HERE / "robustness" / env / "robustness.csv", OURS),
                             (QUICK / "unknown-mu" / env / "robustness.csv", ("hyperl", "hyperl_sac"))):  # fmt: skip
            if path.exists():
                rows += [r for r in read_csv(path) if r["agent"] in agents]
        cells: dict[tuple[str, str], dict[int, list[tuple[float, int]]]] = defaultdict(lambda: defaultdict(list))
        for r in rows:
            source = r["params_source"] if r["params_source"] != "noisy" else f"noisy:{float(r['sigma']):g}"
            cells[(r["agent"], source)][int(r["seed"])].append((float(r["return_mean"]), int(r["episodes"])))
        for agent in [a for a in (*OURS, "hyperl", "hyperl_sac") if (a, "true") in cells]:
            values, seeds = [], len(cells[(agent, "true")])
            for source in ("true", "nominal", "noisy:0.5"):
                # per seed the episode-weighted mean over the in- and out-of-range rows, then the mean over seeds
                per_seed = [sum(m * n for m, n in parts) / sum(n for _, n in parts)
                            for parts in cells.get((agent, source), {}).values()]  # fmt: skip
                values.append(f"{np.mean(per_seed):.1f}" if per_seed else "—")
            lines.append(f"| {env} | {agent} | {seeds} | " + " | ".join(values) + " |")
    return lines


def main() -> None:
    rows = []
    for env in TASKS:
        runs = task_runs(env)
        if not any(runs.get(a) for a in OURS):
            print(f"{env}: no finished runs of {' or '.join(OURS)} yet")
            continue
        plot_curves(env, runs)
        rows += final_rows(env, runs)
    write_final(rows)
    (HERE / "mpc_gap.md").write_text("\n".join(mpc_gap_lines()) + "\n")
    (HERE / "robustness.md").write_text("\n".join(robustness_lines()) + "\n")
    print((HERE / "final.md").read_text())


if __name__ == "__main__":
    main()

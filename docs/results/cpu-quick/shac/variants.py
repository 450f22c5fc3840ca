"""The SHAC study's variants against its rows: ``python docs/results/cpu-quick/shac/variants.py``.

The study's runs (``runs/``) were made with the target value net keeping 0.8 of itself at each update (TorchRL's
``SoftUpdate(tau=0.2)``). The variants, each against the one it changes: the same commands with SHAC's own rate,
``target_keep`` 0.2 (the default now), in ``rerun/runs/``, against the study; and with that rate a stochastic
reparameterised actor (``agent.stochastic_actor=true``) in ``stochastic/runs/``, against ``rerun/``. Per task and
agent it prints the final evaluation's IQM with rliable's 95% interval for both, and P(variant > baseline) with
its interval; where a folder's ``optimal-control/<env>/`` holds ``python -m hyperrl.control``'s ``oc_gap.csv``,
also the cost against MPC's on the 32 shared instances and the reach rate (for the example, against LQR's inside
its range, from ``lqr-gap/gap_summary.csv``).
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from summarize import read_csv  # this folder's, on the path when run as a script

from hyperrl.report.statistics import improvement_text, iqm_text

HERE = Path(__file__).resolve().parent
LABELS = {
    "": "target_keep 0.8 (the study)",
    "rerun": "target_keep 0.2",
    "stochastic": "target_keep 0.2, stochastic actor",
}
VARIANTS = {"rerun": "", "stochastic": "rerun"}  # variant folder -> the folder it is compared with ("": the study)


def finals(runs: Path) -> dict[tuple[str, str], dict[int, float]]:
    """(env, agent) -> seed -> final evaluation return, of the finished runs below ``runs``."""
    table: dict[tuple[str, str], dict[int, float]] = defaultdict(dict)
    for path in sorted(runs.glob("*/*/seed*/summary.json")):
        summary = json.loads(path.read_text())
        table[(summary["env"], summary["agent"])][summary["seed"]] = summary["final_eval_return"]
    return table


def gap(folder: Path, env: str, agent: str) -> str:
    """Cost / the optimum's and the reach rate: MPC's on the gyre's and KS's 32 instances (``optimal-control/``), the
    exact LQR's inside the example's range (``lqr-gap/``); '—' where the folder has no such run."""
    if env == "reaction_diffusion":
        path = folder / "lqr-gap" / "gap_summary.csv"
        rows = [r for r in read_csv(path) if r["agent"] == agent and r["cells"] == "inside"] if path.exists() else []
        return f"{float(rows[0]['cost_ratio_mean']):.2f} (LQR's) | —" if rows else "— | —"
    path = folder / "optimal-control" / env / "oc_gap.csv"
    if not path.exists():
        return "— | —"
    rows = read_csv(path)
    mpc = next(float(r["return_mean"]) for r in rows if r["agent"] == "mpc")
    mine = [r for r in rows if r["agent"] == agent]
    ratio = np.array([float(r["return_mean"]) for r in mine]) / mpc
    reach = [float(r["reach_rate"]) for r in mine if r.get("reach_rate")]
    reached = f"{np.mean(reach):.0%}" if reach else "—"
    return f"{ratio.mean():.2f} ± {ratio.std():.2f} | {reached}"


def main() -> None:
    columns = ("task", "agent", "target net, actor", "seeds", "final IQM [95% CI]", "P(variant > baseline)",
               "cost / MPC's (the example: LQR's)", "reach")  # fmt: skip
    print("| " + " | ".join(columns) + " |\n|---|---|---|---:|---|---|---:|---:|")
    for name, baseline in VARIANTS.items():
        before = finals(HERE / baseline / "runs")
        for (env, agent), seeds in sorted(finals(HERE / name / "runs").items()):
            base = before[(env, agent)]
            old = np.array([base[s] for s in sorted(base)])
            new = np.array([seeds[s] for s in sorted(seeds)])
            for folder, what, scores, better in (
                (HERE / baseline, LABELS[baseline], old, "—"),
                (HERE / name, LABELS[name], new, improvement_text(new, old)),
            ):
                print(f"| {env} | {agent} | {what} | {scores.size} | {iqm_text(scores)} | {better} | "
                      f"{gap(folder, env, agent)} |")  # fmt: skip


if __name__ == "__main__":
    main()

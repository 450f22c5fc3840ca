"""The imitation study's table: ``python docs/results/cpu-quick/optimum/dagger/table.py [--env gyre_param]``.

``--env reaction_diffusion`` (the example) measures against the exact optimum instead of MPC: each seed's cost
against the clipped LQR's, averaged over the map's cells inside and outside the training range, from
``examples/reaction_diffusion/gap.py``'s ``gap.csv`` (``lqr-gap/`` here and ``../../shac/lqr-gap/``); P over the
32 instances is then P over each seed's mean return on the cells inside the range.

Per agent of ``runs/<env>/`` (dagger, hyperl_dagger), and for hyperl_shac of the SHAC study
(``../../shac/runs/<env>/``, the runs its tables rest on), it prints: the final evaluation's IQM with rliable's
95% interval, P(agent > hyperl_shac) on those returns and on each seed's mean return over the 32 MPC instances
(``optimal-control/<env>/oc_gap.csv``, from ``python -m hyperrl.control``), the cost against MPC's there (mean ±
std over seeds), the reach rate and median steps to reach, how many times cheaper than MPC the policy acts per step
(both timed in the same ``hyperrl.control`` call), and a run's seconds and its teacher's CPU-seconds, with the
CPU-hours of all the agent's runs. Intervals and probabilities need 3 seeds of both sides. Where
``../finetune/runs/<env>/`` holds runs, a row for each SHAC agent fine-tuning a DAgger agent's policies (hyperl_shac
from hyperl_dagger, shac from dagger; both stages' seconds), and P(fine-tuned > the policy it started from).
"""

from __future__ import annotations

import argparse
import csv
import json
from pathlib import Path

import numpy as np

from hyperrl.report.statistics import improvement_text, iqm_text

HERE = Path(__file__).resolve().parent
SHAC = HERE.parents[1] / "shac"
REFERENCE = "hyperl_shac"
FINETUNE = HERE.parent / "finetune"  # SHAC runs started from the DAgger runs' actors (conf/study/finetune.yaml)
STARTED_FROM = {"hyperl_shac": "hyperl_dagger", "shac": "dagger"}  # the fine-tuning agent: the policy it started from


def summaries(runs: Path, agent: str) -> dict[int, dict]:
    """seed -> summary.json of the finished runs of ``agent`` in ``runs``."""
    found = (json.loads(p.read_text()) for p in sorted((runs / agent).glob("seed*/summary.json")))
    return {s["seed"]: s for s in found}


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


def instances(gap_csv: Path, agent: str) -> tuple[dict[int, dict], dict]:
    """seed -> the agent's rows of ``oc_gap.csv``, and MPC's row."""
    rows = read_rows(gap_csv)
    mpc = next(r for r in rows if r["agent"] == "mpc")
    return {int(r["seed"]): r for r in rows if r["agent"] == agent}, mpc


def lqr_instances(gap_csv: Path, agent: str) -> dict[int, dict]:
    """seed -> the agent's mean return and cost against LQR's over the cells inside and outside the training range."""
    cells: dict[int, dict[str, list[dict]]] = {}
    for r in read_rows(gap_csv):
        if r["agent"] == agent:
            cells.setdefault(int(r["seed"]), {"True": [], "False": []})[r["in_training_range"]].append(r)
    return {
        seed: {
            "return_mean": np.mean([float(r["return_mean"]) for r in by["True"]]),
            "outside_return": np.mean([float(r["return_mean"]) for r in by["False"]]),
            "inside": np.mean([float(r["cost_ratio"]) for r in by["True"]]),
            "outside": np.mean([float(r["cost_ratio"]) for r in by["False"]]),
        }
        for seed, by in cells.items()
    }


def print_hypernetwork_against_mlp(scores: dict[str, dict[str, np.ndarray]]) -> None:
    """P(hyperl_dagger > dagger) on each of the score sets both agents have (``{agent: {name: per-seed scores}}``)."""
    if {"dagger", "hyperl_dagger"} <= scores.keys():
        hyper, mlp = scores["hyperl_dagger"], scores["dagger"]
        parts = (f"{name} {improvement_text(hyper[name], mlp[name], key=f'hyper {name}')}" for name in hyper)
        print("\nP(hyperl_dagger > dagger): " + "; ".join(parts))


def against(scores: np.ndarray, reference: dict[str, np.ndarray] | None, name: str, key: str) -> str:
    """P(scores > the reference's ``name`` scores) with its interval; ``—`` in the reference's own row (None)."""
    return "—" if reference is None else improvement_text(scores, reference[name], key=key)


def run_cost_cells(runs: dict[int, dict]) -> list[str]:
    """A row's last cells: the range of a run's seconds and of its teacher's CPU-seconds, and all runs' CPU-hours."""
    seconds = [r["seconds"] for r in runs.values()]
    teacher = [r.get("teacher_cpu_seconds") for r in runs.values()]
    return [
        f"{min(seconds):,.0f}–{max(seconds):,.0f}",
        "—" if None in teacher else f"{min(teacher):,.0f}–{max(teacher):,.0f}",
        f"{sum(seconds) / 3600:.2f}",
    ]


def lqr_row(
    agent: str, runs: dict[int, dict], gaps: dict[int, dict], reference: dict | None
) -> tuple[str, dict[str, np.ndarray]]:
    """The example's row of ``agent`` and its per-seed scores: as :func:`row`, with LQR's cost in place of MPC's."""
    seeds = sorted(runs)
    finals = np.array([runs[s]["final_eval_return"] for s in seeds])
    returns = np.array([gaps[s]["return_mean"] for s in seeds])
    inside, outside = (np.array([gaps[s][cells] for s in seeds]) for cells in ("inside", "outside"))
    cells = [
        agent,
        ", ".join(map(str, seeds)),
        iqm_text(finals, key=agent),
        against(finals, reference, "final", key=f"final {agent}"),
        f"{inside.mean():.3f} ± {inside.std():.3f}",
        against(returns, reference, "inside", key=f"lqr {agent}"),
        f"{outside.mean():.2f} ± {outside.std():.2f}",
        *run_cost_cells(runs),
    ]
    outside_returns = np.array([gaps[s]["outside_return"] for s in seeds])
    return "| " + " | ".join(cells) + " |", {"final": finals, "inside": returns, "outside": outside_returns}


def example_table(env: str) -> None:
    """The example's table against the exact optimum (the SHAC study's ``lqr-gap/`` for hyperl_shac)."""
    shac_row, reference = lqr_row(
        REFERENCE,
        summaries(SHAC / "runs" / env, REFERENCE),
        lqr_instances(SHAC / "lqr-gap" / "gap.csv", REFERENCE),
        None,
    )
    print(f"{env}: gap.py's map (cells inside and outside the training range); final evaluation: 100 episodes\n")
    print(
        "| agent | seeds | final IQM [95% CI] | P(agent > hyperl_shac), final | cost / LQR's, inside | "
        "P(agent > hyperl_shac), inside | cost / LQR's, outside | seconds per run | teacher CPU s per run | "
        "CPU-hours, all runs |"
    )
    print("|---|---|---|---|---:|---|---:|---:|---:|---:|")
    scores = {}
    for agent in ("dagger", "hyperl_dagger"):
        runs = summaries(HERE / "runs" / env, agent)
        if runs:
            gaps = lqr_instances(HERE / "lqr-gap" / env / "gap.csv", agent)
            text, scores[agent] = lqr_row(agent, runs, gaps, reference)
            print(text)
    print(shac_row)
    print_hypernetwork_against_mlp(scores)


def row(
    agent: str, runs: dict[int, dict], gaps: dict[int, dict], mpc: dict, reference: dict | None, pooled: dict
) -> tuple[str, dict[str, np.ndarray]]:
    """The row of ``agent`` and its per-seed scores (``reference``: hyperl_shac's, None in its own row); reach and
    steps from ``pooled`` (``diagnosis/reach.csv``) where ``gaps`` lacks them."""
    seeds = sorted(runs)
    finals = np.array([runs[s]["final_eval_return"] for s in seeds])
    returns = np.array([float(gaps[s]["return_mean"]) for s in seeds])
    cost = returns / float(mpc["return_mean"])
    reach = [float(gaps[s]["reach_rate"]) for s in seeds if gaps[s].get("reach_rate")]
    steps = [float(gaps[s]["steps_to_reach"]) for s in seeds if gaps[s].get("steps_to_reach")]
    if reach:
        reach_text, steps_text = f"{np.mean(reach):.0%} ± {100 * np.std(reach):.0f}", f"{np.mean(steps):.0f}"
    elif pooled:
        reach_text, steps_text = f"{float(pooled['reach_rate']):.0%}", f"{float(pooled['median_steps_to_reach']):.0f}"
    else:
        reach_text = steps_text = "—"
    cheaper = float(mpc["seconds_per_step"]) / np.mean([float(gaps[s]["seconds_per_step"]) for s in seeds])
    cells = [
        agent,
        ", ".join(map(str, seeds)),
        iqm_text(finals, key=agent),
        against(finals, reference, "final", key=f"final {agent}"),
        f"{cost.mean():.2f} ± {cost.std():.2f}",
        against(returns, reference, "32 instances", key=f"oc {agent}"),
        reach_text,
        steps_text,
        f"{cheaper:,.0f}x",
        *run_cost_cells(runs),
    ]
    return "| " + " | ".join(cells) + " |", {"final": finals, "32 instances": returns}


def finetuned_row(env: str, agent: str, reference: dict) -> dict[str, np.ndarray] | None:
    """Print the row of ``agent`` fine-tuning ``STARTED_FROM[agent]``'s policies (``../finetune/``), if its runs
    exist, and return its per-seed scores. Its seconds and CPU-hours are both stages', DAgger's and SHAC's."""
    tuned = summaries(FINETUNE / "runs" / env, agent)
    if not tuned:
        return None
    imitated = summaries(HERE / "runs" / env, STARTED_FROM[agent])
    both = {
        seed: {
            **run,
            "seconds": run["seconds"] + imitated[seed]["seconds"],
            "teacher_cpu_seconds": imitated[seed].get("teacher_cpu_seconds"),
        }
        for seed, run in tuned.items()
    }
    gaps, mpc = instances(FINETUNE / "optimal-control" / env / "oc_gap.csv", agent)
    text, scores = row(f"{STARTED_FROM[agent]}, then {agent}", both, gaps, mpc, reference, {})
    print(text)
    return scores


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env", default="gyre_param")
    env = parser.parse_args().env
    if env == "reaction_diffusion":
        return example_table(env)
    shac_gaps, shac_mpc = instances(SHAC / "optimal-control" / env / "oc_gap.csv", REFERENCE)
    reach_csv = HERE.parent / "diagnosis" / "reach.csv"  # the SHAC study's oc_gap.csv predates its reach column
    pooled = {r["controller"]: r for r in read_rows(reach_csv)}
    shac_reach = pooled.get(REFERENCE, {}) if env == "gyre_param" else {}
    shac_row, reference = row(
        REFERENCE, summaries(SHAC / "runs" / env, REFERENCE), shac_gaps, shac_mpc, None, shac_reach
    )
    print(f"{env}: the 32 MPC instances (seed 123456); final evaluation: the protocol's 100 episodes\n")
    print(
        "| agent | seeds | final IQM [95% CI] | P(agent > hyperl_shac), final | cost / MPC's | "
        "P(agent > hyperl_shac), 32 instances | reaches the goal | steps to reach (median) | "
        "acts cheaper per step than MPC | seconds per run | teacher CPU s per run | CPU-hours, all runs |"
    )
    print("|---|---|---|---|---:|---|---:|---:|---:|---:|---:|---:|")
    gap_csv = HERE / "optimal-control" / env / "oc_gap.csv"
    scores = {}
    for agent in ("dagger", "hyperl_dagger"):
        runs = summaries(HERE / "runs" / env, agent)
        if runs:
            gaps, mpc = instances(gap_csv, agent)
            text, scores[agent] = row(agent, runs, gaps, mpc, reference, {})
            print(text)
    tuned = {agent: finetuned_row(env, agent, reference) for agent in STARTED_FROM}
    print(shac_row)
    print_hypernetwork_against_mlp(scores)
    for agent, after in tuned.items():
        if after is not None and (source := STARTED_FROM[agent]) in scores:
            before = scores[source]
            parts = (f"{name} {improvement_text(after[name], before[name], key=f'tuned {name}')}" for name in after)
            print(f"P({source}, then {agent} > {source}, the policy it started from): " + "; ".join(parts))


if __name__ == "__main__":
    main()

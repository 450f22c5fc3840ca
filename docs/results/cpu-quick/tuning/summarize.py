"""The tuning study's grid, each agent's chosen setting and the sensitivity figure: ``python summarize.py``.

Reads the grid runs under ``runs/<env>/<agent>/<tune_lr>_<tune_width>/seed<N>`` (the tuning seeds), and writes
beside this file, for the tasks whose whole grid is finished (a task still running only gets its count of finished
runs in ``tuned.md``):

- ``grid.csv`` and ``grid.md``: per (env, agent, setting) the finished tuning seeds, their final evaluation
  returns, and the interquartile mean with rliable's 95% stratified-bootstrap interval
  (:func:`hyperrl.report.statistics.iqm_with_interval`; none from fewer than 3 seeds);
- ``selection.csv``: per (env, agent) the setting of highest IQM. Where it is the agent's own yaml setting
  (``lr-own_w-own``, or ``lr3e-4_w-own`` for the MLP agents, whose own pair is 3e-4/3e-4), the committed runs of
  seeds 0-4 serve;
- ``sensitivity_<env>.png``: final IQM against the learning rate per agent (and width), with the intervals;
- ``tuned.csv`` and ``tuned.md``: per task whose grid and evaluation runs are all finished, every agent untuned
  (its own setting, the committed runs of seeds 0-4) beside tuned (its chosen setting on seeds 0-4): the IQM of
  the final evaluation with its interval, and P(hyperl > agent) and P(hyperl_sac > agent) with rliable's
  intervals, untuned against untuned and tuned against tuned; then the Stable-Baselines3 rows of
  ``sb3/sb3_peer.csv`` (``benchmarks/sb3_peer.py``) that hold all five seeds, against the tuned hyperl and
  hyperl_sac.

- ``edge/edge.md``, where ``edge/runs`` holds runs past the grid's edge (the MLP agents at 3e-3):
  each finished edge setting's IQM on the tuning seeds beside its agent's grid winner, and, for an edge setting
  that beats the winner and has seeds 0-4, its evaluation IQM and P(hyperl > agent), P(hyperl_sac > agent)
  against the tuned leaders. The selection itself stays the grid's.

``--commands`` prints the training commands (Hydra overrides, to which ``-m`` is appended) of the chosen
settings on the evaluation seeds 0-4 that the committed runs do not already hold; ``--edge-commands`` those of
each agent's best edge setting that beats its grid winner, into ``edge/runs``.
"""

from __future__ import annotations

import argparse
import csv
import functools
import math
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from hyperrl.report.runs import agent_sort_key, load_runs  # noqa: E402
from hyperrl.report.statistics import MIN_SEEDS, iqm_with_interval, probability_of_improvement  # noqa: E402
from hyperrl.training.protocol import Protocol  # noqa: E402

HERE = Path(__file__).resolve().parent
TUNING_SEEDS = (100, 101, 102)
EVAL_SEEDS = (0, 1, 2, 3, 4)
COMMITTED_RUNS = HERE.parent / "runs"  # the main study's runs: every agent at its own setting on seeds 0-4
LEADERS = ("hyperl", "hyperl_sac")
GRID = {  # the settings each agent family gets (conf/study/tuning.yaml, run.sh)
    "hyper": [f"{lr}_w-own" for lr in ("lr1e-4", "lr3e-4", "lr1e-3", "lr-own")],
    "mlp": [f"{lr}_{w}" for lr in ("lr1e-4", "lr3e-4", "lr1e-3") for w in ("w-own", "w400-300")],
}
FAMILY = {"hyperl": "hyper", "hyperl_sac": "hyper", "td3": "mlp", "sac": "mlp"}
OWN_SETTING = {"hyper": "lr-own_w-own", "mlp": "lr3e-4_w-own"}
COLUMNS = ["env", "agent", "setting", "actor_lr", "critic_lr", "hidden", "seeds", "final_returns", "iqm", "low", "high"]


def _iqm(scores: np.ndarray, key: str) -> tuple[float, float, float]:
    """The IQM and its interval; none from fewer than :data:`MIN_SEEDS` seeds."""
    return iqm_with_interval(scores, key=key) if len(scores) >= MIN_SEEDS else (math.nan,) * 3


def grid_rows(runs_dir: Path) -> list[dict]:
    """One row per (env, agent, setting) of the finished grid runs."""
    groups: dict[tuple[str, str, str], list] = defaultdict(list)
    for run in load_runs([runs_dir]):
        if run.finished and run.seed in TUNING_SEEDS:
            groups[(run.env, run.agent, run.path.parent.name)].append(run)
    rows = []
    for (env, agent, setting), runs in sorted(groups.items(), key=lambda kv: (kv[0][0], agent_sort_key(kv[0][1]))):
        finals = np.array([r.final_eval_return for r in sorted(runs, key=lambda r: r.seed)])
        hidden = OmegaConf.load(runs[0].path / "config.yaml").agent.hidden
        point, low, high = _iqm(finals, key=f"{env}/{agent}/{setting}")
        rows.append(
            {
                "env": env,
                "agent": agent,
                "setting": setting,
                "actor_lr": runs[0].actor_lr,
                "critic_lr": runs[0].critic_lr,
                "hidden": "-".join(map(str, hidden)),
                "seeds": len(finals),
                "final_returns": " ".join(f"{v:.2f}" for v in finals),
                "iqm": point,
                "low": low,
                "high": high,
            }
        )
    return rows


def selection(rows: list[dict]) -> list[dict]:
    """Per (env, agent): the setting of highest IQM once the agent's whole grid is done, else ``pending``."""
    by_agent: dict[tuple[str, str], dict[str, dict]] = defaultdict(dict)
    for row in rows:
        by_agent[(row["env"], row["agent"])][row["setting"]] = row
    chosen = []
    for (env, agent), settings in by_agent.items():
        family = FAMILY[agent]
        done = [s for s in GRID[family] if settings.get(s, {}).get("seeds", 0) == len(TUNING_SEEDS)]
        best = max(done, key=lambda s: settings[s]["iqm"]) if len(done) == len(GRID[family]) else None
        chosen.append(
            {
                "env": env,
                "agent": agent,
                "settings_done": f"{len(done)}/{len(GRID[family])}",
                "chosen": best or "pending",
                "chosen_iqm": settings[best]["iqm"] if best else math.nan,
                "own_setting": OWN_SETTING[family],
                "own_iqm": settings.get(OWN_SETTING[family], {}).get("iqm", math.nan),
                "committed_runs_serve": best == OWN_SETTING[family] if best else "",
            }
        )
    return chosen


def grid_finished(chosen: list[dict]) -> set[str]:
    """The tasks where every agent's whole grid is finished, so that each has its chosen setting."""
    envs = {c["env"] for c in chosen}
    return {
        env
        for env in envs
        if {c["agent"] for c in chosen if c["env"] == env} == set(FAMILY)
        and all(c["chosen"] != "pending" for c in chosen if c["env"] == env)
    }


def write_csv(path: Path, rows: list[dict]) -> None:
    if not rows:
        return
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows({k: f"{v:.2f}" if isinstance(v, float) else v for k, v in row.items()} for row in rows)


def grid_markdown(rows: list[dict]) -> str:
    lines = ["| env | agent | setting | lr actor / critic | hidden | seeds | final returns | IQM [95% CI] |"]
    lines.append("|---|---|---|---|---|---:|---|---|")
    for r in rows:
        interval = "n < 3: no interval" if math.isnan(r["iqm"]) else f"{r['iqm']:.2f} [{r['low']:.2f}, {r['high']:.2f}]"
        lines.append(
            f"| {r['env']} | {r['agent']} | {r['setting']} | {r['actor_lr']:g} / {r['critic_lr']:g} | {r['hidden']} "
            f"| {r['seeds']} | {r['final_returns']} | {interval} |"
        )
    return "\n".join(lines) + "\n"


def _errorbar(ax, points: list[dict], **style) -> Any:
    """The cost (minus the return: every reward is minus a cost) on a log axis, its interval as the bar."""
    x = [p["actor_lr"] for p in points]
    cost = np.array([-p["iqm"] for p in points])
    err = np.array([[p["high"] - p["iqm"] for p in points], [p["iqm"] - p["low"] for p in points]])
    return ax.errorbar(x, cost, yerr=err, capsize=3, **style)


def plot_sensitivity(rows: list[dict], out_dir: Path) -> list[Path]:
    """Final IQM against the learning rate (actor and critics together): a panel per agent, a line per width.

    The panels share a log axis of the cost (minus the return), lower is better, so that a run-away seed does
    not flatten the rest and each agent's spread across the grid compares with the others'. The agent's own
    pair (hyperl's actor 1e-4 and critics 3e-4) is a square at the actor's rate.
    """
    paths = []
    for env in sorted({r["env"] for r in rows}):
        done = [r for r in rows if r["env"] == env and not math.isnan(r["iqm"])]
        agents = sorted({r["agent"] for r in done}, key=agent_sort_key)
        if not agents:
            continue
        fig, axes = plt.subplots(1, len(agents), figsize=(3.2 * len(agents), 3.4), dpi=100, squeeze=False, sharey=True)
        for ax, agent in zip(axes[0], agents, strict=True):
            mine = [r for r in done if r["agent"] == agent]
            for hidden in sorted({r["hidden"] for r in mine}):
                points = [r for r in mine if r["hidden"] == hidden]
                same_lr = sorted((p for p in points if p["actor_lr"] == p["critic_lr"]), key=lambda p: p["actor_lr"])
                bar = _errorbar(ax, same_lr, marker="o", label=f"{hidden}, actor = critics")
                own = [p for p in points if p["actor_lr"] != p["critic_lr"]]
                if own:
                    label = f"actor {own[0]['actor_lr']:g}, critics {own[0]['critic_lr']:g}"
                    _errorbar(ax, own, marker="s", linestyle="none", color=bar[0].get_color(), label=label)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_title(agent)
            ax.set_xlabel("learning rate")
            ax.legend(fontsize=7)
        axes[0][0].set_ylabel("final eval cost = -return, lower is better\n(IQM of the tuning seeds, 95% CI)")
        fig.suptitle(f"{env}: sensitivity to the learning rate")
        fig.tight_layout()
        path = out_dir / f"sensitivity_{env}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def evaluation_command(env: str, agent: str, setting: str) -> str:
    """The training command of ``setting`` (``<tune_lr>_<tune_width>``) on the evaluation seeds 0-4."""
    tune_lr, tune_width = setting.split("_")
    return (
        f"python train.py +study=tuning env={env} agent={agent} tune_lr={tune_lr} "
        f"tune_width={tune_width} seed=0,1,2,3,4"
    )


def eval_commands(chosen: list[dict]) -> list[str]:
    """The training commands of the chosen settings that the committed runs do not hold (seeds 0-4)."""
    return [
        evaluation_command(c["env"], c["agent"], c["chosen"])
        for c in chosen
        if c["chosen"] not in ("pending", c["own_setting"])
    ]


def finished_evaluation_runs(env: str, agent: str, setting: str, own: str, runs_dir: Path) -> list:
    """The finished runs of seeds 0-4 at ``setting``: the committed ones where it is the agent's own."""
    root = COMMITTED_RUNS / env / agent if setting == own else runs_dir / env / agent / setting
    return [r for r in load_runs([root]) if r.finished and r.seed in EVAL_SEEDS] if root.exists() else []


def evaluation_scores(env: str, agent: str, setting: str, own: str, runs_dir: Path) -> np.ndarray | None:
    """Final evaluation returns of seeds 0-4 at ``setting``, by seed; ``None`` until all five are finished."""
    runs = finished_evaluation_runs(env, agent, setting, own, runs_dir)
    if sorted(r.seed for r in runs) != list(EVAL_SEEDS):
        return None
    return np.array([r.final_eval_return for r in sorted(runs, key=lambda r: r.seed)])


def evaluation_progress(chosen: list[dict], runs_dir: Path) -> dict[str, tuple[int, int]]:
    """Per task whose grid is finished: the finished evaluation runs of its changed settings, and how many it needs."""
    progress = {}
    for env in grid_finished(chosen):
        changed = [c for c in chosen if c["env"] == env and c["chosen"] != c["own_setting"]]
        done = sum(
            len(finished_evaluation_runs(env, c["agent"], c["chosen"], c["own_setting"], runs_dir)) for c in changed
        )
        progress[env] = (done, len(changed) * len(EVAL_SEEDS))
    return progress


def _put(row: dict, name: str, estimate: tuple[float, float, float]) -> None:
    row[name], row[f"{name}_low"], row[f"{name}_high"] = estimate


def _improvement(leader: np.ndarray | None, other: np.ndarray, key: str) -> tuple[float, float, float]:
    if leader is None or len(leader) < MIN_SEEDS or len(other) < MIN_SEEDS:
        return (math.nan,) * 3
    return probability_of_improvement(leader, other, key=key)


@functools.cache
def committed_budget(env: str) -> tuple[int, int]:
    """The training episodes and the episode length of the committed runs of ``env`` (hyperl's seed 0)."""
    config = OmegaConf.load(COMMITTED_RUNS / env / "hyperl" / "seed0" / "config.yaml")
    protocol = Protocol(**OmegaConf.to_container(config.protocol))
    return protocol.total_episodes, protocol.episode_steps(config.env.max_steps)


def sb3_rows(csv_path: Path) -> dict[str, dict[str, np.ndarray]]:
    """Per env, the final returns of each SB3 configuration that has all the evaluation seeds, at the committed
    runs' budget (a smoke run of fewer or shorter episodes is not the table's)."""
    if not csv_path.exists():
        return {}
    scores: dict[str, dict[str, dict[int, float]]] = defaultdict(lambda: defaultdict(dict))
    with open(csv_path, newline="") as fh:
        for row in csv.DictReader(fh):
            budget = (int(row["total_episodes"]), int(row["max_steps"]))
            if budget == committed_budget(row["env"]) and int(row["seed"]) in EVAL_SEEDS:
                scores[row["env"]][row["agent"]][int(row["seed"])] = float(row["final_eval_return"])
    return {
        env: {
            label: np.array([by_seed[s] for s in EVAL_SEEDS])
            for label, by_seed in labels.items()
            if set(by_seed) == set(EVAL_SEEDS)
        }
        for env, labels in scores.items()
    }


def comparison_rows(chosen: list[dict], runs_dir: Path, peers: dict[str, dict[str, np.ndarray]]) -> list[dict]:
    """Untuned beside tuned per agent, then the SB3 rows, for every task whose runs are all finished."""
    rows = []
    for env in sorted(grid_finished(chosen)):
        agents = {c["agent"]: c for c in chosen if c["env"] == env}
        own = {a: c["own_setting"] for a, c in agents.items()}
        untuned = {a: evaluation_scores(env, a, own[a], own[a], runs_dir) for a in agents}
        chosen_setting = {a: c["chosen"] for a, c in agents.items()}
        tuned = {a: evaluation_scores(env, a, chosen_setting[a], own[a], runs_dir) for a in agents}
        if any(v is None for v in (*untuned.values(), *tuned.values())):
            continue
        for agent in sorted(agents, key=agent_sort_key):
            row = {"env": env, "agent": agent, "untuned_setting": own[agent], "tuned_setting": chosen_setting[agent]}
            for stage, scores, setting in (("untuned", untuned, own), ("tuned", tuned, chosen_setting)):
                key = f"{env}/{agent}/{setting[agent]}"  # the same runs get the same bootstrap, whatever the stage
                _put(row, f"{stage}_iqm", _iqm(scores[agent], key))
                for leader in LEADERS:
                    leading = None if leader == agent else scores[leader]
                    _put(
                        row,
                        f"p_{leader}_{stage}",
                        _improvement(leading, scores[agent], f"{leader}/{setting[leader]}/{key}"),
                    )
            row["untuned_returns"] = " ".join(f"{v:.2f}" for v in untuned[agent])
            row["tuned_returns"] = " ".join(f"{v:.2f}" for v in tuned[agent])
            rows.append(row)
        for label, scores in sorted(peers.get(env, {}).items()):
            row = {"env": env, "agent": label, "untuned_setting": "", "tuned_setting": "as named"}
            _put(row, "tuned_iqm", _iqm(scores, f"{env}/{label}"))
            for leader in LEADERS:
                _put(
                    row,
                    f"p_{leader}_tuned",
                    _improvement(tuned[leader], scores, f"{leader}/{chosen_setting[leader]}/{env}/{label}"),
                )
            row["tuned_returns"] = " ".join(f"{v:.2f}" for v in scores)
            rows.append(row)
    return rows


def edge_rows(edge_grid: list[dict], chosen: list[dict], runs_dir: Path, edge_dir: Path) -> list[dict]:
    """Each finished setting past the grid's edge against its agent's grid winner, on the tuning seeds; where it
    beats the winner and its seeds 0-4 are finished, their IQM and the tuned leaders' P against them."""
    winners = {(c["env"], c["agent"]): c for c in chosen}
    rows = []
    for edge in (r for r in edge_grid if r["seeds"] == len(TUNING_SEEDS) and (r["env"], r["agent"]) in winners):
        winner = winners[(edge["env"], edge["agent"])]
        row = {**edge, "winner": winner["chosen"], "winner_iqm": winner["chosen_iqm"]}
        row["beats_winner"] = edge["iqm"] > winner["chosen_iqm"]
        # Only a winning edge setting has seeds 0-4; "" as its own setting: none of its runs are the committed ones.
        scores = (
            evaluation_scores(edge["env"], edge["agent"], edge["setting"], "", edge_dir)
            if row["beats_winner"]
            else None
        )
        if scores is not None:
            key = f"{edge['env']}/{edge['agent']}/{edge['setting']}"
            _put(row, "eval_iqm", _iqm(scores, key))
            for leader in LEADERS:
                own = OWN_SETTING[FAMILY[leader]]
                setting = winners[(edge["env"], leader)]["chosen"]
                leading = evaluation_scores(edge["env"], leader, setting, own, runs_dir)
                _put(row, f"p_{leader}_eval", _improvement(leading, scores, f"{leader}/{setting}/{key}"))
        rows.append(row)
    return rows


def edge_commands(rows: list[dict], edge_dir: Path) -> list[str]:
    """Per agent, the training command of seeds 0-4 at its best edge setting, where that beats its grid winner."""
    best: dict[tuple[str, str], dict] = {}
    for row in (r for r in rows if r["beats_winner"]):
        key = (row["env"], row["agent"])
        if key not in best or row["iqm"] > best[key]["iqm"]:
            best[key] = row
    return [
        f"{evaluation_command(env, agent, row['setting'])} hydra.sweep.dir={edge_dir}"
        for (env, agent), row in sorted(best.items())
    ]


def edge_markdown(rows: list[dict]) -> str:
    lines = [
        "IQM of the final evaluation (100 episodes) with its 95% interval: on the tuning seeds 100-102 beside the "
        "agent's grid winner; on the evaluation seeds 0-4 where the edge setting beats the winner, with P against "
        "the tuned hyperl and hyperl_sac.",
        "",
        "| env | agent | setting | tuning seeds: final returns | IQM | grid winner | its IQM | beats it | "
        "seeds 0-4: IQM | P(hyperl > agent) | P(hyperl_sac > agent) |",
        "|---|---|---|---|---:|---|---:|---|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['env']} | {r['agent']} | {r['setting']} | {r['final_returns']} "
            f"| {r['iqm']:.1f} [{r['low']:.1f}, {r['high']:.1f}] "
            f"| {r['winner']} | {r['winner_iqm']:.1f} | {'yes' if r['beats_winner'] else 'no'} "
            f"| {_cell(r, 'eval_iqm', 1)} | {_cell(r, 'p_hyperl_eval')} | {_cell(r, 'p_hyperl_sac_eval')} |"
        )
    return "\n".join(lines) + "\n"


def _cell(row: dict, name: str, digits: int = 2) -> str:
    point = row.get(name, math.nan)
    if math.isnan(point):
        return "—"
    return f"{point:.{digits}f} [{row[f'{name}_low']:.{digits}f}, {row[f'{name}_high']:.{digits}f}]"


def comparison_markdown(
    rows: list[dict], chosen: list[dict], grid: list[dict], evaluations: dict[str, tuple[int, int]] | None = None
) -> str:
    """The tuned and untuned tables per finished task, and the count of finished runs of the others.

    ``evaluations`` is :func:`evaluation_progress`: a task whose grid is finished counts its evaluation runs.
    """
    lines = []
    for env in sorted({r["env"] for r in rows}):
        lines += [
            f"## {env}",
            "",
            "IQM of the final evaluation (100 episodes) over seeds 0-4 with its 95% stratified-bootstrap interval; "
            "P(X > agent) with its interval, untuned against untuned and tuned against tuned.",
            "",
            "| agent | untuned setting | untuned IQM | tuned setting | tuned IQM | P(hyperl > agent) untuned "
            "| tuned | P(hyperl_sac > agent) untuned | tuned |",
            "|---|---|---:|---|---:|---:|---:|---:|---:|",
        ]
        for r in (r for r in rows if r["env"] == env):
            lines.append(
                f"| {r['agent']} | {r['untuned_setting'] or '—'} | {_cell(r, 'untuned_iqm', 1)} | {r['tuned_setting']} "
                f"| {_cell(r, 'tuned_iqm', 1)} | {_cell(r, 'p_hyperl_untuned')} | {_cell(r, 'p_hyperl_tuned')} "
                f"| {_cell(r, 'p_hyperl_sac_untuned')} | {_cell(r, 'p_hyperl_sac_tuned')} |"
            )
        lines.append("")
    finished = {r["env"] for r in rows}
    for env in sorted({c["env"] for c in chosen} - finished):
        done = sum(r["seeds"] for r in grid if r["env"] == env)
        total = len(TUNING_SEEDS) * sum(len(GRID[f]) for f in FAMILY.values())
        status = f"{done} of the grid's {total} runs are finished."
        if env in (evaluations or {}):
            finished_evaluations, needed = evaluations[env]
            status += f" {finished_evaluations} of the {needed} evaluation runs of its changed settings are finished."
        lines += [f"## {env}: pending", "", status, ""]
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=HERE / "runs")
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--sb3", type=Path, default=HERE / "sb3" / "sb3_peer.csv", help="benchmarks/sb3_peer.py's rows")
    parser.add_argument("--edge", type=Path, default=HERE / "edge" / "runs", help="runs past the grid's edge")
    parser.add_argument("--commands", action="store_true", help="print the evaluation-seed commands and stop")
    parser.add_argument("--edge-commands", action="store_true", help="the same for the edge settings that win")
    args = parser.parse_args()
    rows = grid_rows(args.runs)
    chosen = selection(rows)
    if args.commands:
        print("\n".join(eval_commands(chosen)))
        return
    # A task whose grid is still running writes nothing but its count of finished runs (in tuned.md).
    tuned_tasks = grid_finished(chosen)
    finished_rows = [r for r in rows if r["env"] in tuned_tasks]
    finished_choices = [c for c in chosen if c["env"] in tuned_tasks]
    edge = edge_rows(grid_rows(args.edge), finished_choices, args.runs, args.edge) if args.edge.exists() else []
    if args.edge_commands:
        print("\n".join(edge_commands(edge, Path(os.path.relpath(args.edge)))))  # train.py runs from the same folder
        return
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "grid.csv", finished_rows)
    write_csv(args.out / "selection.csv", finished_choices)
    (args.out / "grid.md").write_text(grid_markdown(finished_rows))
    plot_sensitivity(finished_rows, args.out)
    compared = comparison_rows(finished_choices, args.runs, sb3_rows(args.sb3))
    write_csv(args.out / "tuned.csv", compared)
    progress = evaluation_progress(finished_choices, args.runs)
    (args.out / "tuned.md").write_text(comparison_markdown(compared, chosen, rows, progress))
    if edge:
        (args.edge.parent / "edge.md").write_text(edge_markdown(edge))


if __name__ == "__main__":
    main()

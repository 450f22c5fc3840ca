"""The tuning study's grid, each agent's chosen setting and the sensitivity figure: ``python summarize.py``.

Reads the grid runs under ``runs/<env>/<agent>/<tune_lr>_<tune_width>/seed<N>`` (the tuning seeds), and writes
beside this file:

- ``grid.csv`` and ``grid.md``: per (env, agent, setting) the finished tuning seeds, their final evaluation
  returns, and the interquartile mean with rliable's 95% stratified-bootstrap interval
  (:func:`hyperrl.report.statistics.iqm_with_interval`; none from fewer than 3 seeds);
- ``selection.csv``: per (env, agent) the setting of highest IQM, once every setting of the agent's grid has all
  its tuning seeds; ``pending`` until then. Where it is the agent's own yaml setting (``lr-own_w-own``, or
  ``lr3e-4_w-own`` for the MLP agents, whose own pair is 3e-4/3e-4), the committed runs of seeds 0-4 serve;
- ``sensitivity_<env>.png``: final IQM against the learning rate per agent (and width), with the intervals.

``--commands`` prints the training commands (Hydra overrides, to which ``-m`` is appended) of the chosen
settings on the evaluation seeds 0-4 that the committed runs do not already hold.
"""

from __future__ import annotations

import argparse
import csv
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from omegaconf import OmegaConf  # noqa: E402

from hyperrl.report.runs import agent_sort_key, load_runs  # noqa: E402
from hyperrl.report.statistics import MIN_SEEDS, iqm_with_interval  # noqa: E402

HERE = Path(__file__).resolve().parent
TUNING_SEEDS = (100, 101, 102)
GRID = {  # the settings each agent family gets (conf/study/tuning.yaml, run.sh)
    "hyper": [f"{lr}_w-own" for lr in ("lr1e-4", "lr3e-4", "lr1e-3", "lr-own")],
    "mlp": [f"{lr}_{w}" for lr in ("lr1e-4", "lr3e-4", "lr1e-3") for w in ("w-own", "w400-300")],
}
FAMILY = {"hyperl": "hyper", "hyperl_sac": "hyper", "td3": "mlp", "sac": "mlp"}
OWN_SETTING = {"hyper": "lr-own_w-own", "mlp": "lr3e-4_w-own"}
COLUMNS = ["env", "agent", "setting", "actor_lr", "critic_lr", "hidden", "seeds", "final_returns", "iqm", "low", "high"]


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
        point, low, high = (
            iqm_with_interval(finals, key=f"{env}/{agent}/{setting}") if len(finals) >= MIN_SEEDS else (math.nan,) * 3
        )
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


def plot_sensitivity(rows: list[dict], out_dir: Path) -> list[Path]:
    """Final IQM against the learning rate (actor and critic together), one line per agent and width."""
    paths = []
    for env in sorted({r["env"] for r in rows}):
        fig, ax = plt.subplots(figsize=(6, 4), dpi=100)
        lines: dict[tuple[str, str], list[dict]] = defaultdict(list)
        for r in rows:
            if r["env"] == env and not math.isnan(r["iqm"]):
                lines[(r["agent"], r["hidden"])].append(r)
        for (agent, hidden), points in sorted(lines.items(), key=lambda kv: agent_sort_key(kv[0][0])):
            same_lr = sorted((p for p in points if p["actor_lr"] == p["critic_lr"]), key=lambda p: p["actor_lr"])
            label = f"{agent} ({hidden})"
            if same_lr:
                x = [p["actor_lr"] for p in same_lr]
                y = np.array([p["iqm"] for p in same_lr])
                err = np.array([[p["iqm"] - p["low"] for p in same_lr], [p["high"] - p["iqm"] for p in same_lr]])
                bar = ax.errorbar(x, y, yerr=err, marker="o", capsize=3, label=label)
                label, color = None, bar[0].get_color()
            else:
                color = None
            for p in points:
                if p["actor_lr"] != p["critic_lr"]:  # the agent's own pair (hyperl's 1e-4 / 3e-4): a lone marker
                    ax.errorbar(
                        [p["actor_lr"]], [p["iqm"]], yerr=[[p["iqm"] - p["low"]], [p["high"] - p["iqm"]]],
                        marker="s", capsize=3, color=color, linestyle="none",
                        label=label or f"{agent}: actor {p['actor_lr']:g}, critics {p['critic_lr']:g}",
                    )  # fmt: skip
        ax.set_xscale("log")
        ax.set_xlabel("learning rate (actor and critics)")
        ax.set_ylabel("final evaluation return, IQM over tuning seeds")
        ax.set_title(f"{env}: sensitivity to the learning rate (95% CI)")
        ax.legend(fontsize=7)
        fig.tight_layout()
        path = out_dir / f"sensitivity_{env}.png"
        fig.savefig(path)
        plt.close(fig)
        paths.append(path)
    return paths


def eval_commands(chosen: list[dict]) -> list[str]:
    """The training commands of the chosen settings that the committed runs do not hold (seeds 0-4)."""
    commands = []
    for c in chosen:
        if c["chosen"] in ("pending", c["own_setting"]):
            continue
        tune_lr, tune_width = c["chosen"].split("_")
        commands.append(
            f"python train.py +study=tuning env={c['env']} agent={c['agent']} tune_lr={tune_lr} "
            f"tune_width={tune_width} seed=0,1,2,3,4"
        )
    return commands


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--runs", type=Path, default=HERE / "runs")
    parser.add_argument("--out", type=Path, default=HERE)
    parser.add_argument("--commands", action="store_true", help="print the evaluation-seed commands and stop")
    args = parser.parse_args()
    rows = grid_rows(args.runs)
    chosen = selection(rows)
    if args.commands:
        print("\n".join(eval_commands(chosen)))
        return
    args.out.mkdir(parents=True, exist_ok=True)
    write_csv(args.out / "grid.csv", rows)
    write_csv(args.out / "selection.csv", chosen)
    (args.out / "grid.md").write_text(grid_markdown(rows))
    plot_sensitivity(rows, args.out)


if __name__ == "__main__":
    main()

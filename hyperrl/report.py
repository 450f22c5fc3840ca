"""Turn finished run folders into the paper's tables (1–4) and figures (training and evaluation curves).

Reads run folders only (``config.yaml``, ``metrics.csv``); it imports nothing else of the package.

    python -m hyperrl.report runs/ multirun/ --out report/
"""

from __future__ import annotations

import argparse
import csv
import math
import sys
from collections import defaultdict
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf

__all__ = ["Run", "load_runs", "results_table", "format_markdown", "plot_curves", "main"]

# The paper's ranking, used to order rows; unknown agents go last, alphabetically.
AGENT_ORDER = ["hyperl", "td3_huber", "td3", "td3_2layers", "td3_nomu"]


@dataclass
class Run:
    """One finished (or interrupted) training run."""

    path: Path
    env: str
    agent: str
    protocol: str
    seed: int
    warmup_episodes: int
    episode: np.ndarray
    returns: np.ndarray
    eval_episode: np.ndarray
    eval_return: np.ndarray

    @property
    def training_score(self) -> float:
        """Average cumulative reward over the training episodes, warm-up removed (paper, Tables 1–4 left)."""
        keep = self.episode > self.warmup_episodes
        return float(self.returns[keep].mean()) if keep.any() else math.nan

    @property
    def eval_score(self) -> float:
        """Average cumulative reward over all evaluations (paper, Tables 1–4 right)."""
        return float(self.eval_return.mean()) if self.eval_return.size else math.nan


def _read_run(folder: Path) -> Run | None:
    metrics, config = folder / "metrics.csv", folder / "config.yaml"
    if not (metrics.exists() and config.exists()):
        return None
    cfg = OmegaConf.load(config)
    with open(metrics, newline="") as fh:
        rows = list(csv.DictReader(fh))
    if not rows:
        return None
    episode = np.array([int(r["episode"]) for r in rows])
    returns = np.array([float(r["return"]) for r in rows])
    evals = [(int(r["episode"]), float(r["eval_return_mean"])) for r in rows if r.get("eval_return_mean")]
    return Run(
        path=folder,
        env=str(cfg.env.name),
        agent=str(cfg.agent.name),
        protocol=str(cfg.protocol.name),
        seed=int(cfg.seed),
        warmup_episodes=int(cfg.protocol.warmup_episodes),
        episode=episode,
        returns=returns,
        eval_episode=np.array([e for e, _ in evals], dtype=int),
        eval_return=np.array([v for _, v in evals], dtype=float),
    )


def load_runs(roots: Iterable[str | Path]) -> list[Run]:
    """Every run folder (one holding ``metrics.csv`` and ``config.yaml``) below ``roots``."""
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


def _group(runs: Sequence[Run]) -> dict[tuple[str, str], list[Run]]:
    groups: dict[tuple[str, str], list[Run]] = defaultdict(list)
    for run in runs:
        groups[(run.env, run.agent)].append(run)
    return dict(sorted(groups.items(), key=lambda kv: (kv[0][0], _agent_key(kv[0][1]))))


def results_table(runs: Sequence[Run]) -> list[dict[str, object]]:
    """Per (env, agent): mean ± std over seeds of the training and the evaluation scores."""
    table = []
    for (env, agent), group in _group(runs).items():
        train = np.array([r.training_score for r in group])
        evals = np.array([r.eval_score for r in group])
        table.append(
            {
                "env": env,
                "agent": agent,
                "seeds": len(group),
                "train_mean": float(np.nanmean(train)) if np.isfinite(train).any() else math.nan,
                "train_std": float(np.nanstd(train)) if np.isfinite(train).any() else math.nan,
                "eval_mean": float(np.nanmean(evals)) if np.isfinite(evals).any() else math.nan,
                "eval_std": float(np.nanstd(evals)) if np.isfinite(evals).any() else math.nan,
            }
        )
    return table


def format_markdown(table: Sequence[dict[str, object]]) -> str:
    """One markdown table per env, the best mean of each column in bold (as in the paper)."""
    out = []
    for env in dict.fromkeys(row["env"] for row in table):
        rows = [row for row in table if row["env"] == env]
        best_train = max((r["train_mean"] for r in rows if math.isfinite(r["train_mean"])), default=None)
        best_eval = max((r["eval_mean"] for r in rows if math.isfinite(r["eval_mean"])), default=None)
        out += [
            f"### {env}",
            "",
            "| agent | seeds | training reward (mean ± std) | evaluation reward (mean ± std) |",
            "|---|---|---|---|",
        ]
        for r in rows:
            train = f"{r['train_mean']:.2f} ± {r['train_std']:.2f}"
            evals = f"{r['eval_mean']:.2f} ± {r['eval_std']:.2f}"
            if r["train_mean"] == best_train:
                train = f"**{train}**"
            if r["eval_mean"] == best_eval:
                evals = f"**{evals}**"
            out.append(f"| {r['agent']} | {r['seeds']} | {train} | {evals} |")
        out.append("")
    return "\n".join(out)


def _smooth(y: np.ndarray, window: int) -> np.ndarray:
    if window <= 1 or y.size < window:
        return y
    kernel = np.ones(window) / window
    padded = np.concatenate([np.full(window - 1, y[0]), y])
    return np.convolve(padded, kernel, mode="valid")


def _band(series: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    n = min(len(y) for _, y in series)
    x = series[0][0][:n]
    ys = np.stack([y[:n] for _, y in series])
    return x, ys.mean(0), ys.std(0)


def plot_curves(runs: Sequence[Run], out_dir: str | Path, smooth: int = 20) -> list[Path]:
    """Figures 2/4/6/8 of the paper: training and evaluation reward vs episode, mean ± std over seeds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    by_env: dict[str, dict[str, list[Run]]] = defaultdict(dict)
    for (env, agent), group in _group(runs).items():
        by_env[env][agent] = group
    paths = []
    for env, agents in by_env.items():
        fig, (ax_train, ax_eval) = plt.subplots(1, 2, figsize=(11, 4), constrained_layout=True)
        for agent, group in agents.items():
            x, mean, std = _band([(r.episode, _smooth(r.returns, smooth)) for r in group])
            (line,) = ax_train.plot(x, mean, label=f"{agent} ({len(group)})")
            ax_train.fill_between(x, mean - std, mean + std, color=line.get_color(), alpha=0.2)
            with_evals = [r for r in group if r.eval_return.size]
            if with_evals:
                x, mean, std = _band([(r.eval_episode, r.eval_return) for r in with_evals])
                ax_eval.errorbar(x, mean, yerr=std, marker="o", capsize=3, color=line.get_color(), label=agent)
        ax_train.set(title=f"{env}: training", xlabel="episode", ylabel=f"return (moving average of {smooth})")
        ax_eval.set(title=f"{env}: evaluation", xlabel="episode", ylabel="mean evaluation return")
        ax_train.legend(fontsize=8)
        ax_eval.legend(fontsize=8)
        path = out_dir / f"{env}_rewards.png"
        fig.savefig(path, dpi=120)
        plt.close(fig)
        paths.append(path)
    return paths


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", help="folders to search for run folders (runs/, multirun/)")
    parser.add_argument("--out", default="report", help="output folder for results.md, results.csv and figures")
    parser.add_argument("--smooth", type=int, default=20, help="moving-average window of the training curves")
    args = parser.parse_args(argv)
    try:
        runs = load_runs(args.roots)
    except FileNotFoundError as err:
        parser.exit(2, f"error: {err}\n")
    if not runs:
        parser.exit(2, f"error: no run folders (with metrics.csv and config.yaml) under {args.roots}\n")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    table = results_table(runs)
    markdown = format_markdown(table)
    (out / "results.md").write_text(markdown)
    with open(out / "results.csv", "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(table[0]))
        writer.writeheader()
        writer.writerows(table)
    figures = plot_curves(runs, out, smooth=args.smooth)
    sys.stdout.write(markdown + "\n")
    sys.stdout.write(f"{len(runs)} runs -> {out / 'results.md'}, {', '.join(str(p) for p in figures)}\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

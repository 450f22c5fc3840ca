"""The report's learning-curve figures, as in the paper's Figures 2/4/6/8 (matplotlib, Agg)."""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np

from hyperrl.report.runs import AGENT_NOTES, AGENT_ORDER, Run, agent_sort_key, group_runs

__all__ = ["agent_colors", "plot_curves"]


def _moving_average(y: np.ndarray, window: int) -> np.ndarray:
    """Trailing mean over ``window`` episodes; the first ones average what there is so far."""
    if window <= 1 or not y.size:
        return y
    total = np.concatenate([[0.0], np.cumsum(y)])
    index = np.arange(1, y.size + 1)
    start = np.maximum(index - window, 0)
    return (total[index] - total[start]) / (index - start)


def _common_grid(series: Sequence[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """Curves of several seeds on the evaluation episodes they share a span of, by linear interpolation.

    Runs on batched envs evaluate after the batch that crosses each multiple of ``eval_every``, so seeds need not
    evaluate at the same episodes.
    """
    lo = max(x[0] for x, _ in series)
    hi = min(x[-1] for x, _ in series)
    grid = np.unique(np.concatenate([x for x, _ in series]))
    grid = grid[(grid >= lo) & (grid <= hi)]
    return grid, np.stack([np.interp(grid, x, y) for x, y in series])


def agent_colors(agents: Iterable[str]) -> dict[str, object]:
    """One colour per agent, the same in every figure: the agent order first, other agents after, by name."""
    import matplotlib

    ordered = sorted(set(agents) | set(AGENT_ORDER), key=agent_sort_key)
    palette = matplotlib.colormaps["tab10" if len(ordered) <= 10 else "tab20"]
    return {agent: palette(i % palette.N) for i, agent in enumerate(ordered)}


def _band(ax, x: np.ndarray, ys: np.ndarray, color: object, label: str, linestyle: str) -> None:
    ax.plot(x, ys.mean(0), color=color, label=label, linestyle=linestyle)
    ax.fill_between(x, ys.min(0), ys.max(0), color=color, alpha=0.2, linewidth=0)


def plot_curves(runs: Sequence[Run], out_dir: str | Path, smooth: int = 20) -> list[Path]:
    """Learning curves per (env, protocol), as in the paper's Figures 2/4/6/8: mean over seeds, min–max band.

    Top row: training return, state cost and action cost per episode (trailing mean over ``smooth`` episodes).
    Bottom row: the same at each evaluation. Returns go on a symlog axis when agents differ by orders of magnitude.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    groups = group_runs(runs)
    colors = agent_colors(agent for _, _, agent in groups)
    panels = {
        (env, protocol): {a: g for (e, p, a), g in groups.items() if (e, p) == (env, protocol)}
        for env, protocol, _ in groups
    }
    paths = []
    for (env, protocol), agents in panels.items():
        fig, axes = plt.subplots(2, 3, figsize=(15, 7.5), constrained_layout=True, sharex=True)
        for agent, group in agents.items():
            style = dict(color=colors[agent], label=f"{agent} ({len(group)})")
            style["linestyle"] = "--" if agent in AGENT_NOTES else "-"
            n = min(r.episode.size for r in group)
            for ax, name in zip(axes[0], ("returns", "state_cost", "action_cost"), strict=True):
                ys = np.stack([_moving_average(getattr(r, name)[:n], smooth) for r in group])
                if np.isfinite(ys).all():
                    _band(ax, group[0].episode[:n], ys, **style)
            for ax, name in zip(axes[1], ("eval_return", "eval_state_cost", "eval_action_cost"), strict=True):
                series = [(r.eval_episode, getattr(r, name)) for r in group]
                series = [(x, y) for x, y in series if x.size and np.isfinite(y).all()]
                if series:
                    grid, ys = _common_grid(series)
                    if grid.size:
                        _band(ax, grid, ys, **style)
        titles = [
            [f"training return (trailing mean of {smooth})", "training state cost", "training action cost"],
            ["evaluation return", "evaluation state cost", "evaluation action cost"],
        ]
        for row, ax_row in enumerate(axes):
            for col, ax in enumerate(ax_row):
                ax.set_title(titles[row][col], fontsize=10)
                if not ax.lines:
                    continue
                if col == 0:
                    values = np.abs(np.concatenate([line.get_ydata() for line in ax.lines]))
                    values = values[values > 0]
                    if values.size and values.max() > 20 * np.median(values):
                        ax.set_yscale("symlog", linthresh=1.0)
                elif all((np.asarray(line.get_ydata()) > 0).all() for line in ax.lines):
                    ax.set_yscale("log")  # a gymnasium task's "cost" is a negated reward and may be negative
            ax_row[0].set_ylabel("return" if row == 0 else "mean evaluation return")
        for ax in axes[1]:
            ax.set_xlabel("training episode")
        warmup = max(r.warmup_episodes for group in agents.values() for r in group)
        for ax in axes[0]:
            ax.axvline(warmup, color="grey", linestyle=":", linewidth=1)  # the random-action warm-up ends here
        legend = {}
        for ax in axes.flat:
            legend.update(zip(*reversed(ax.get_legend_handles_labels()), strict=True))
        fig.legend(legend.values(), legend.keys(), loc="outside right upper", fontsize=9, title="agent (seeds)")
        fig.suptitle(f"{env}, protocol {protocol}: mean over seeds, band from min to max")
        path = out_dir / f"curves_{env}_{protocol}.png"
        fig.savefig(path, dpi=110)
        plt.close(fig)
        paths.append(path)
    return paths

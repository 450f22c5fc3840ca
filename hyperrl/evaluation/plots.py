"""Figures that need envs and policies: the systems figures, controlled rollouts, generalization maps and curves.

Each figure comes from one function here; the notebooks and ``python -m hyperrl.evaluate`` call them.
Functions that roll out policies return the data as well as the figure, so a user can plot it their way.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from matplotlib.figure import Figure
from matplotlib.patches import Rectangle
from tensordict import TensorDict
from torchrl.envs import Transform, TransformedEnv

from hyperrl.dynamics import KSSolver, ftle_field
from hyperrl.envs import make_env
from hyperrl.envs.rollouts import rollout_from

__all__ = [
    "PAPER_KS_NUS",
    "PAPER_GYRE_PAIRS",
    "ks_uncontrolled_figure",
    "ftle_fields_figure",
    "ks_controlled_rollouts",
    "ks_controlled_figure",
    "gyre_rollouts",
    "gyre_trajectories_figure",
    "cost_curves_figure",
    "generalization_map",
    "map_grid_figure",
    "generalization_curve_figure",
    "ks_rollout_figures",
    "gyre_rollout_figures",
]

PAPER_KS_NUS = (0.0, 0.2, -0.25, -0.1)  # paper figure "KS_nu"
PAPER_GYRE_PAIRS = ((0.1, 2 * math.pi / 10), (0.2, 2 * math.pi / 10), (0.3, 2 * math.pi / 10), (0.1, 2 * math.pi / 6))


def _panel_grid(n: int, cols: int, size: tuple[float, float], **kwargs) -> tuple[Figure, np.ndarray]:
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(
        rows, cols, figsize=(size[0] * cols, size[1] * rows), squeeze=False, constrained_layout=True, **kwargs
    )
    for ax in axes.flat[n:]:
        ax.set_visible(False)
    return fig, axes


# ---------------------------------------------------------------------------- the systems
@torch.no_grad()
def ks_uncontrolled_figure(
    nus: Sequence[float] = PAPER_KS_NUS, duration: float = 300.0, seed: int = 0, every: int = 5
) -> Figure:
    """Uncontrolled KS solutions ``s(x, t)`` on ``[0, duration]`` for each ``nu`` (paper figure "KS_nu").

    All values of nu are integrated in one batched solver call per step, from the same small random
    smooth state, so the panels differ by nu alone.
    """
    solver = KSSolver(dtype=torch.float64)
    generator = torch.Generator().manual_seed(seed)
    modes = torch.arange(1, 5, dtype=torch.float64)
    phase = 2 * math.pi * modes[:, None] * solver.x[None, :] / solver.length
    coeffs = 0.1 * torch.randn(2, 4, generator=generator, dtype=torch.float64)
    y = (coeffs[0] @ torch.cos(phase) + coeffs[1] @ torch.sin(phase)).expand(len(nus), -1).clone()
    nu = torch.tensor(nus, dtype=torch.float64)
    no_action = torch.zeros(len(nus), solver.actuators.shape[0], dtype=torch.float64)
    frames = [y]
    for _ in range(round(duration / solver.dt / every)):
        y = solver.advance(y, no_action, nu, every)
        frames.append(y)
    states = torch.stack(frames, 1)  # (nu, time, x)
    fig, axes = _panel_grid(len(nus), 2, (6.0, 2.6), sharex=True, sharey=True)
    for ax, s, value in zip(axes.flat, states, nus, strict=False):
        im = ax.imshow(
            s.T.numpy(), aspect="auto", origin="lower", cmap="RdBu_r", vmin=-3, vmax=3,
            extent=[0, duration, 0, solver.length],
        )  # fmt: skip
        ax.set(title=f"nu = {value:g}", xlabel="t", ylabel="x")
    fig.colorbar(im, ax=axes, label="s(x, t)")
    return fig


def ftle_fields_figure(
    pairs: Sequence[tuple[float, float]] = PAPER_GYRE_PAIRS, eps: float = 0.25, horizon: float = 10.0
) -> Figure:
    """Forward FTLE fields over ``horizon`` at ``t0 = 0`` for each ``(A, omega)`` (paper figure "FTLE_gyro_param")."""
    fig, axes = _panel_grid(len(pairs), 2, (6.0, 3.2))
    for ax, (A, omega) in zip(axes.flat, pairs, strict=False):
        xs, ys, field = ftle_field(A, eps, omega, t0=0.0, horizon=horizon, dt=0.1, nx=300, ny=150)
        im = ax.pcolormesh(xs, ys, field, cmap="viridis", shading="auto")
        ax.set(title=f"A = {A:g}, omega = {omega:.3f}", aspect="equal", xlabel="x", ylabel="y")
        fig.colorbar(im, ax=ax, label="FTLE")
    return fig


# ---------------------------------------------------------------------------- controlled rollouts
def _rollout(env, policy, start: TensorDict, record_state: bool, transform=None) -> TensorDict:
    if transform is not None:  # a fresh transform per policy: every policy sees the same noise draws
        env = TransformedEnv(env, transform())
    if not record_state:
        return rollout_from(env, policy, start)
    # The state before each action (the one the step's state cost measures): the start, then after each step.
    env.reset(start.clone())
    states: list[torch.Tensor] = [env.state]
    rollout = rollout_from(env, policy, start, callback=lambda e, td: states.append(e.state))
    rollout.set("full_state", torch.stack(states[: rollout.shape[-1]], dim=rollout.ndim - 1))
    return rollout


@torch.no_grad()
def ks_controlled_rollouts(
    env_cfg: Mapping[str, Any],
    policies: Mapping[str, Any],
    nu: float = 0.25,
    y_ref: float = -1.0,
    seed: int = 0,
    max_steps: int | None = None,
    transform: Callable[[], Transform] | None = None,
) -> dict[str, TensorDict]:
    """One KS episode per policy at ``(nu, y_ref)``, all from the same initial state.

    ``transform`` builds what each policy's env is wrapped in (e.g. a :mod:`hyperrl.estimation` source of mu).

    Each rollout holds the env's keys plus ``full_state`` ``(T, n_points)``, the whole KS state before each action.
    """
    env = make_env(env_cfg, batch_size=1, seed=seed, max_steps=max_steps)
    params = torch.tensor([[[y_ref, nu]]], dtype=torch.float64)
    start = env.shared_starts(params).reshape(-1)
    return {
        name: _rollout(env, policy, start, record_state=True, transform=transform)[0]
        for name, policy in policies.items()
    }


def ks_controlled_figure(rollouts: Mapping[str, TensorDict], env_cfg: Mapping[str, Any]) -> Figure:
    """Space–time images of the state, the control ``u(x, t)`` and ``|y - y_ref|``: one column per agent."""
    env = make_env(env_cfg, batch_size=1, seed=0)
    interval, length = env.control_interval, env.solver.length
    actuators = env.solver.actuators.double()
    names = list(rollouts)
    fig, axes = plt.subplots(3, len(names), figsize=(3.6 * len(names), 7.5), squeeze=False, constrained_layout=True)
    for col, name in enumerate(names):
        rollout = rollouts[name]
        state = rollout["full_state"].double()
        control = rollout["action"].double() @ actuators
        y_ref = float(rollout["params"][0, 0])
        extent = [0, state.shape[0] * interval, 0, length]
        for row, (data, label, cmap, limits) in enumerate(
            (
                (state, "s(x, t)", "RdBu_r", (-3, 3)),
                (control, "u(x, t)", "PuOr_r", (-1, 1)),
                ((state - y_ref).abs(), "|y - y_ref|", "magma", (0, 3)),
            )
        ):
            ax = axes[row, col]
            im = ax.imshow(
                data.T.numpy(), aspect="auto", origin="lower", cmap=cmap, vmin=limits[0], vmax=limits[1],
                extent=extent,
            )  # fmt: skip
            if row == 0:
                ret = float(rollout["next", "reward"].sum())
                ax.set_title(f"{name}\nreturn {ret:.1f}")
            ax.set(xlabel="t after burn-in" if row == 2 else None, ylabel="x" if col == 0 else None)
            if col == len(names) - 1:
                fig.colorbar(im, ax=axes[row, :], label=label)
    nu = float(next(iter(rollouts.values()))["params"][0, 1])
    fig.suptitle(f"KS controlled, nu = {nu:g}, y_ref = {y_ref:g}")
    return fig


@torch.no_grad()
def gyre_rollouts(
    env_cfg: Mapping[str, Any],
    policies: Mapping[str, Any],
    pairs: Sequence[tuple[float, float]] = PAPER_GYRE_PAIRS,
    seed: int = 0,
    max_steps: int | None = None,
    transform: Callable[[], Transform] | None = None,
) -> dict[str, TensorDict]:
    """One gyre episode per ``(A, omega)`` pair and policy, all pairs with the same start and target.

    ``transform`` builds what each policy's env is wrapped in (e.g. a :mod:`hyperrl.estimation` source of mu).
    """
    env = make_env(env_cfg, batch_size=len(pairs), seed=seed, max_steps=max_steps)
    params = torch.full((len(pairs), 1, env.params_dim), math.nan, dtype=torch.float64)
    params[:, 0, 2:] = torch.tensor(pairs, dtype=torch.float64)
    start = env.shared_starts(params).reshape(-1)
    return {
        name: _rollout(env, policy, start, record_state=False, transform=transform) for name, policy in policies.items()
    }


def _first_episode(rollout: TensorDict) -> int:
    done = rollout["next", "done"].reshape(-1)
    return int(done.nonzero()[0]) + 1 if done.any() else done.numel()


def gyre_trajectories_figure(rollouts: Mapping[str, TensorDict], eps: float = 0.25) -> Figure:
    """Paths over the FTLE field of each episode's ``(A, omega)``: one row per agent, one column per pair."""
    names = list(rollouts)
    first = rollouts[names[0]]
    pairs = [tuple(float(v) for v in first["params"][i, 0, 2:]) for i in range(first.shape[0])]
    fields = [ftle_field(A, eps, omega, t0=0.0, horizon=10.0, dt=0.1, nx=200, ny=100) for A, omega in pairs]
    fig, axes = plt.subplots(
        len(names), len(pairs), figsize=(4.2 * len(pairs), 2.3 * len(names)), squeeze=False, constrained_layout=True
    )
    for row, name in enumerate(names):
        for col, (xs, ys, field) in enumerate(fields):
            ax, episode = axes[row, col], rollouts[name][col]
            steps = _first_episode(episode)
            path = torch.cat([episode["observation"][:1, :2], episode["next", "observation"][:steps, :2]]).numpy()
            target = episode["params"][0, :2].numpy()
            ax.pcolormesh(xs, ys, field, cmap="Greys", shading="auto")
            ax.plot(path[:, 0], path[:, 1], "--", color="m", lw=1.2)
            ax.plot(*path[0], "o", mfc="none", mec="m", ms=8)
            ax.plot(*target, "x", color="m", ms=9, mew=2)
            ax.plot(*path[-1], "h", color="gold", ms=8)
            ret = float(episode["next", "reward"][:steps].sum())
            ax.set(xlim=(0, 2), ylim=(0, 1), aspect="equal", xticks=[], yticks=[])
            ax.set_title(f"{name}: A={pairs[col][0]:g}, w={pairs[col][1]:.2f}, R={ret:.1f}", fontsize=8)
    return fig


def cost_curves_figure(rollouts: Mapping[str, TensorDict], title: str = "") -> Figure:
    """State cost and action cost per step of each agent's episodes (mean over the batch of episodes)."""
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.4), constrained_layout=True)
    for name, rollout in rollouts.items():
        for ax, key in zip(axes, ("state_cost", "action_cost"), strict=True):
            cost = rollout["next", key].double().reshape(-1, rollout.shape[-1]).mean(0)
            ax.plot(cost.numpy(), label=name, lw=1.2)
    for ax, key in zip(axes, ("state cost", "action cost"), strict=True):
        ax.set(xlabel="control step", ylabel=key, yscale="log")
    axes[0].legend(fontsize=8)
    fig.suptitle(title)
    return fig


# ---------------------------------------------------------------------------- generalization maps
def generalization_map(
    ax,
    values: np.ndarray,
    axis_1: tuple[str, np.ndarray],
    axis_2: tuple[str, np.ndarray],
    training_box: tuple[tuple[float, float], tuple[float, float]] | None = None,
    title: str = "",
    cmap: str = "viridis",
    limits: tuple[float, float] | None = None,
):
    """Draw ``values`` ``(n_1, n_2)`` as a heatmap, axis 1 horizontal, with the training range outlined."""
    (name_1, v1), (name_2, v2) = axis_1, axis_2

    def edges(v: np.ndarray) -> np.ndarray:
        if len(v) == 1:
            return np.array([v[0] - 0.5, v[0] + 0.5])
        mid = (v[1:] + v[:-1]) / 2
        return np.concatenate([[2 * v[0] - mid[0]], mid, [2 * v[-1] - mid[-1]]])

    vmin, vmax = limits if limits is not None else (None, None)
    im = ax.pcolormesh(edges(v1), edges(v2), values.T, cmap=cmap, vmin=vmin, vmax=vmax, shading="flat")
    if training_box is not None:
        (lo_1, hi_1), (lo_2, hi_2) = training_box
        # A fixed value (equal ends) is drawn as a line of the width of one cell.
        pad_1 = 0.0 if hi_1 > lo_1 else (v1[-1] - v1[0]) / max(len(v1) - 1, 1) / 4
        pad_2 = 0.0 if hi_2 > lo_2 else (v2[-1] - v2[0]) / max(len(v2) - 1, 1) / 4
        ax.add_patch(
            Rectangle(
                (lo_1 - pad_1, lo_2 - pad_2), hi_1 - lo_1 + 2 * pad_1, hi_2 - lo_2 + 2 * pad_2,
                fill=False, ec="red", lw=1.8, ls="--",
            )
        )  # fmt: skip
    ax.set(xlabel=name_1, ylabel=name_2, title=title)
    return im


def map_grid_figure(
    maps: Mapping[str, np.ndarray],
    axis_1: tuple[str, np.ndarray],
    axis_2: tuple[str, np.ndarray],
    training_boxes: Mapping[str, Any] | None = None,
    label: str = "return",
    diverging: bool = False,
    suptitle: str = "",
) -> Figure:
    """One heatmap per entry of ``maps`` on a shared colour scale (symmetric about 0 when ``diverging``)."""
    stacked = np.stack(list(maps.values()))
    if diverging:
        bound = float(np.nanmax(np.abs(stacked))) or 1.0
        limits, cmap = (-bound, bound), "RdBu"
    else:
        limits, cmap = (float(np.nanmin(stacked)), float(np.nanmax(stacked))), "viridis"
    fig, axes = _panel_grid(len(maps), min(len(maps), 3), (4.6, 3.6))
    for ax, (title, values) in zip(axes.flat, maps.items(), strict=False):
        box = (training_boxes or {}).get(title)
        im = generalization_map(ax, values, axis_1, axis_2, box, title, cmap, limits)
    fig.colorbar(im, ax=axes, label=label)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    return fig


def _shade_training_range(ax, training_range: tuple[float, float] | None) -> None:
    if training_range is None:
        return
    low, high = training_range
    if high > low:
        ax.axvspan(low, high, color="red", alpha=0.08, lw=0, label="training range")
    else:  # a fixed value: a line
        ax.axvline(low, color="red", alpha=0.5, ls="--", label="training value")


def generalization_curve_figure(
    curves: Mapping[str, np.ndarray],
    axis: tuple[str, np.ndarray],
    training_range: tuple[float, float] | None = None,
    differences: Mapping[str, np.ndarray] | None = None,
    suptitle: str = "",
) -> Figure:
    """The return against one parameter: per entry of ``curves`` (``(seeds, n)``: each seed's curve) the mean over
    its seeds, each seed thin, the training range shaded; with ``differences`` (``{title: (n,)}``), a second panel.

    Example:
        >>> values = np.array([0.25, 1.0, 2.75])
        >>> fig = generalization_curve_figure({"td3 (2 seeds)": np.zeros((2, 3))}, ("m", values), (0.5, 2.0))
        >>> len(fig.axes), fig.axes[0].get_xlabel()
        (1, 'm')
        >>> plt.close(fig)
    """
    name, values = axis
    panels = 2 if differences else 1
    fig, axes = plt.subplots(1, panels, figsize=(5.6 * panels, 3.8), squeeze=False, constrained_layout=True)
    ax = axes[0, 0]
    for k, (label, runs) in enumerate(curves.items()):
        runs = np.atleast_2d(runs)
        ax.plot(values, runs.T, color=f"C{k % 10}", lw=0.7, alpha=0.35)  # one thin line per seed
        ax.plot(values, runs.mean(0), color=f"C{k % 10}", lw=1.8, marker="o", ms=3, label=label)
    _shade_training_range(ax, training_range)
    ax.set(xlabel=name, ylabel="return", title="mean over seeds (thin: each seed)")
    ax.legend(fontsize=7)
    if differences:
        ax = axes[0, 1]
        for label, diff in differences.items():
            ax.plot(values, diff, lw=1.5, marker="o", ms=3, label=label)
        ax.axhline(0.0, color="k", lw=0.8)
        _shade_training_range(ax, training_range)
        ax.set(xlabel=name, ylabel="return difference", title="differences of the means (above 0: the first better)")
        ax.legend(fontsize=7)
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    return fig


# ---------------------------------------------------------------------------- rollout figures, by system
def ks_rollout_figures(
    env_cfg: Mapping[str, Any],
    policies: Mapping[str, Any],
    max_steps: int | None = None,
    transform: Callable[[], Transform] | None = None,
) -> dict[str, Figure]:
    """``KSEnv.rollout_figures``: the controlled solutions at ``nu = 0.25, y_ref = -1`` and their cost curves."""
    data = ks_controlled_rollouts(env_cfg, policies, nu=0.25, y_ref=-1.0, max_steps=max_steps, transform=transform)
    name = env_cfg.get("name", "ks")
    return {
        "ks_controlled": ks_controlled_figure(data, env_cfg),
        "costs": cost_curves_figure({k: v[None] for k, v in data.items()}, f"{name}: nu = 0.25, y_ref = -1"),
    }


def gyre_rollout_figures(
    env_cfg: Mapping[str, Any],
    policies: Mapping[str, Any],
    max_steps: int | None = None,
    transform: Callable[[], Transform] | None = None,
) -> dict[str, Figure]:
    """``GyreEnv.rollout_figures``: the paths over the FTLE field of the four (A, omega) pairs and their costs."""
    data = gyre_rollouts(env_cfg, policies, max_steps=max_steps, transform=transform)
    name = env_cfg.get("name", "gyre")
    return {
        "gyre_trajectories": gyre_trajectories_figure(data, float(env_cfg.get("eps", 0.25))),
        "costs": cost_curves_figure(data, f"{name}: the four (A, omega) pairs"),
    }

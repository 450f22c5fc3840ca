"""Generalization maps and curves: a policy evaluated on every cell of a grid over two parameters (a map) or one
(a curve), in one batched rollout.

Each system's class says which parameters its map spans and how many episodes a cell gets (``map_axes``, with
two entries or one, and ``map_episodes_per_cell``); every cell faces the same episodes (common random numbers).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict
from torchrl.envs import Transform, TransformedEnv

from hyperrl.envs import SYSTEMS, make_env, resolve_system
from hyperrl.envs.rollouts import rollout_from, rollout_returns
from hyperrl.evaluation.rollouts import seeded_random_actions

__all__ = [
    "CURVE_MARGIN",
    "DEFAULT_AXES",
    "DEFAULT_EPISODES_PER_CELL",
    "GridAxis",
    "curve_range",
    "evaluate_grid",
    "grid_values",
    "map_axes",
    "map_episodes_per_cell",
]

# A curve's default span beyond the training range, as a share of its width on each side: half, so that the training
# range is the middle half of the curve (where no end is held away from 0).
CURVE_MARGIN = 0.5


@dataclass(frozen=True)
class GridAxis:
    """One axis of a generalization map: a parameter by name, and the range its cells span."""

    name: str
    low: float
    high: float


def curve_range(low: float, high: float, margin: float | None = None) -> tuple[float, float]:
    """A curve's default span of a parameter trained over ``[low, high]``: widened by ``margin`` of its width
    (default :data:`CURVE_MARGIN`) on each side, inside and outside the training range.

    A range of one sign keeps it (a mass, a length, a friction: the simulator may fail at 0): its end nearest 0
    goes at most half way there. A fixed value (equal ends) is widened by ``margin`` of its size.

    Example:
        >>> curve_range(-0.25, 0.25), curve_range(0.5, 2.0), curve_range(0.0, 1.0)
        ((-0.5, 0.5), (0.25, 2.75), (0.0, 1.5))
    """
    margin = CURVE_MARGIN if margin is None else margin
    width = (high - low) or abs(low) or 1.0
    wide_low, wide_high = low - margin * width, high + margin * width
    if low >= 0:
        wide_low = max(wide_low, low / 2)
    if high <= 0:
        wide_high = min(wide_high, high / 2)
    return wide_low, wide_high


def map_axes(env_cfg: Mapping[str, Any], names: Sequence[str] | None = None) -> tuple[GridAxis, ...]:
    """The axes of ``env_cfg``'s generalization map (two) or curve (one): the class's ``map_axes`` by default.

    A class that declares none gets its first two parameters over their training ranges (``<name>_range``), or,
    with one parameter, a curve over its training range widened by :func:`curve_range`. ``names`` (one or two
    parameters) chooses the axes: each spans its range in the class's ``map_axes`` where that names it, else its
    training range (widened for a curve).

    Example:
        >>> map_axes({"system": "gyre"})
        (GridAxis(name='A', low=0.05, high=0.6), GridAxis(name='omega', low=0.3, high=4.5))
        >>> map_axes({"system": "gyre"}, ["omega"]), map_axes({"system": "ks", "nu_range": [0, 0.2]}, ["nu"])
        ((GridAxis(name='omega', low=0.3, high=4.5),), (GridAxis(name='nu', low=-0.5, high=0.5),))
    """
    cls = resolve_system(env_cfg.get("system"))
    if names is None and cls.map_axes is not None:
        return tuple(GridAxis(str(name), float(low), float(high)) for name, low, high in cls.map_axes)
    env = make_env(env_cfg, batch_size=1, seed=0)
    params = list(env.param_names)
    if names is None:
        names = params[:2]
    names = [str(name) for name in names]
    if not 1 <= len(names) <= 2 or len(set(names)) < len(names):
        raise ValueError(f"a map spans two different parameters and a curve one, got {' '.join(names) or 'none'}")
    unknown = [name for name in names if name not in params]
    if unknown:
        label = env_cfg.get("name", cls.__name__)
        raise ValueError(f"{unknown[0]!r} is not a parameter of {label}; its parameters are {', '.join(params)}")
    declared = {str(name): (float(low), float(high)) for name, low, high in cls.map_axes or ()}
    missing = [name for name in names if name not in declared and not hasattr(env, f"{name}_range")]
    if missing:
        has = "declares no map_axes and has" if cls.map_axes is None else "has"
        raise ValueError(f"{cls.__name__} {has} no {missing[0]}_range to map over")
    axes = []
    for name in names:
        low, high = declared.get(name) or tuple(map(float, getattr(env, f"{name}_range")))
        if name not in declared and len(names) == 1:
            low, high = curve_range(low, high)
        axes.append(GridAxis(name, low, high))
    return tuple(axes)


def map_episodes_per_cell(env_cfg: Mapping[str, Any]) -> int:
    """Episodes per cell of a generalization map of ``env_cfg``'s system (its class's ``map_episodes_per_cell``).

    Example:
        >>> map_episodes_per_cell({"system": "ks"})
        16
    """
    return int(resolve_system(env_cfg.get("system")).map_episodes_per_cell)


# The library's own systems' defaults by short name, read from their classes.
DEFAULT_AXES: dict[str, tuple[GridAxis, ...]] = {name: map_axes({"system": name}) for name in SYSTEMS}
DEFAULT_EPISODES_PER_CELL: dict[str, int] = {name: map_episodes_per_cell({"system": name}) for name in SYSTEMS}


def grid_values(axes: tuple[GridAxis, ...], cells: int) -> tuple[torch.Tensor, ...]:
    """The cell centres' values along each axis, ``cells`` per axis, end points included."""
    if cells < 1:
        raise ValueError(f"a grid needs at least 1 cell per axis, got {cells}")
    return tuple(  # type: ignore[return-value]
        torch.linspace(a.low, a.high, cells, dtype=torch.float64) if cells > 1 else torch.tensor([a.low]) for a in axes
    )


@torch.no_grad()
def evaluate_grid(
    env_cfg: Mapping[str, Any],
    policy,
    grid: Mapping[str, torch.Tensor],
    episodes_per_cell: int,
    seed: int,
    device: torch.device | str = "cpu",
    max_steps: int | None = None,
    transform: Transform | None = None,
) -> TensorDict:
    """Evaluate ``policy`` on every cell of ``grid`` (``{param name: values}``, a product of two axes, or one axis).

    All ``cells x episodes_per_cell`` episodes run in one batched rollout of the env ``env_cfg``, with the
    parameters given through ``reset(td)``. The parameters not on the grid (the gyre's target) and the
    initial states are drawn per episode index from ``seed`` and shared by all cells
    (:meth:`~hyperrl.envs.ParametricEnv.shared_starts`), so every policy and every cell faces the same
    episodes (of ``max_steps`` steps, the env's own length by default). A ``transform`` (fresh: it is appended
    to this call's env) changes what the policy sees, e.g. :class:`hyperrl.estimation.NoisyParams`; the starts
    stay those of the bare env. Returns a TensorDict of batch ``(n_axis1, n_axis2)`` (``(n_axis1,)`` for one
    axis) with ``return_mean``, ``return_std``, ``state_cost_mean``, ``length_mean``, ``reach_rate`` (the
    share of episodes that ended by the system's termination), ``steps_to_reach`` (their mean length; NaN where
    none did), ``returns`` ``(..., episodes)`` and the axis values.

    Example:
        >>> import torch
        >>> from hyperrl.envs import GyreEnv
        >>> cfg = {"name": "gyre", "system": "gyre", "max_steps": 20}
        >>> out = evaluate_grid(cfg, None, {"A": torch.tensor([0.1, 0.3]), "omega": torch.tensor([0.6])}, 4, seed=0)
        >>> out["return_mean"].shape
        torch.Size([2, 1])
    """
    if episodes_per_cell < 1:
        raise ValueError(f"episodes_per_cell must be >= 1, got {episodes_per_cell}")
    axis_names, values = list(grid), list(grid.values())
    if len(axis_names) not in (1, 2):
        raise ValueError(f"a grid spans one or two parameters, got {len(axis_names)}: {', '.join(axis_names)}")
    shape = tuple(len(v) for v in values)
    if 0 in shape:
        counts = ", ".join(f"{name} has {n} values" for name, n in zip(axis_names, shape, strict=True))
        raise ValueError(f"the grid is empty: {counts}")
    n_cells = math.prod(shape)
    env = make_env(env_cfg, batch_size=n_cells * episodes_per_cell, seed=seed, device=device, max_steps=max_steps)
    if transform is not None:
        env = TransformedEnv(env, transform)
    names = list(env.param_names)
    for name in axis_names:
        if name not in names:
            raise ValueError(f"{name!r} is not a parameter of {env_cfg.get('name')}; its parameters are {names}")
    meshes = torch.meshgrid(*(v.double() for v in values), indexing="ij")
    params = torch.full((n_cells, episodes_per_cell, env.params_dim), math.nan, dtype=torch.float64)
    for name, mesh in zip(axis_names, meshes, strict=True):  # one or two axes, every cell at once
        params[..., names.index(name)] = mesh.reshape(-1, 1)
    with seeded_random_actions(seed, device) if policy is None else nullcontext():
        result = rollout_returns(rollout_from(env, policy, env.shared_starts(params).reshape(-1)))
    returns = result["return"].double().reshape(*shape, episodes_per_cell)
    reached = result["terminated"].reshape(*shape, episodes_per_cell)
    steps_reaching = torch.where(reached, result["length"].double().reshape(reached.shape), torch.nan)
    return TensorDict(
        {
            **dict(zip(axis_names, meshes, strict=True)),
            "return_mean": returns.mean(-1),
            "return_std": returns.std(-1, unbiased=False),
            "state_cost_mean": result["state_cost"].double().reshape(*shape, -1).mean(-1),
            "length_mean": result["length"].double().reshape(*shape, -1).mean(-1),
            # where an episode ends by the system's termination (the gyre's goal): how often, and how fast
            "reach_rate": reached.double().mean(-1),
            "steps_to_reach": steps_reaching.nanmean(-1),
            "returns": returns,
        },
        batch_size=shape,
    )

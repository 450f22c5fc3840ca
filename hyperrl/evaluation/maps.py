"""Generalization maps: a policy evaluated on every cell of a grid over two parameters, in one batched rollout.

Each system's class says which two parameters its map spans and how many episodes a cell gets (``map_axes``,
``map_episodes_per_cell``); every cell faces the same episodes (common random numbers).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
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
    "DEFAULT_AXES",
    "DEFAULT_EPISODES_PER_CELL",
    "GridAxis",
    "evaluate_grid",
    "grid_values",
    "map_axes",
    "map_episodes_per_cell",
]


@dataclass(frozen=True)
class GridAxis:
    """One axis of a generalization map: a parameter by name, and the range its cells span."""

    name: str
    low: float
    high: float


def map_axes(env_cfg: Mapping[str, Any]) -> tuple[GridAxis, GridAxis]:
    """The default generalization map of ``env_cfg``'s system: its class's ``map_axes``.

    A class that declares none gets its first two parameters over their training ranges (``<name>_range``).

    Example:
        >>> map_axes({"system": "gyre"})
        (GridAxis(name='A', low=0.05, high=0.6), GridAxis(name='omega', low=0.3, high=4.5))
    """
    cls = resolve_system(env_cfg.get("system"))
    if cls.map_axes is not None:
        return tuple(GridAxis(str(name), float(low), float(high)) for name, low, high in cls.map_axes)  # type: ignore[return-value]
    env = make_env(env_cfg, batch_size=1, seed=0)
    if len(env.param_names) < 2:
        raise ValueError(
            f"{env_cfg.get('name', cls.__name__)} has one parameter, {env.param_names[0]}; a map needs two"
        )
    missing = [name for name in env.param_names[:2] if not hasattr(env, f"{name}_range")]
    if missing:
        raise ValueError(f"{cls.__name__} declares no map_axes and has no {missing[0]}_range to map over")
    return tuple(GridAxis(name, *map(float, getattr(env, f"{name}_range"))) for name in env.param_names[:2])  # type: ignore[return-value]


def map_episodes_per_cell(env_cfg: Mapping[str, Any]) -> int:
    """Episodes per cell of a generalization map of ``env_cfg``'s system (its class's ``map_episodes_per_cell``).

    Example:
        >>> map_episodes_per_cell({"system": "ks"})
        16
    """
    return int(resolve_system(env_cfg.get("system")).map_episodes_per_cell)


# The library's own systems' defaults by short name, read from their classes.
DEFAULT_AXES: dict[str, tuple[GridAxis, GridAxis]] = {name: map_axes({"system": name}) for name in SYSTEMS}
DEFAULT_EPISODES_PER_CELL: dict[str, int] = {name: map_episodes_per_cell({"system": name}) for name in SYSTEMS}


def grid_values(axes: tuple[GridAxis, GridAxis], cells: int) -> tuple[torch.Tensor, torch.Tensor]:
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
    """Evaluate ``policy`` on every cell of ``grid`` (``{param name: values}``, a product of two axes).

    All ``cells x episodes_per_cell`` episodes run in one batched rollout of the env ``env_cfg``, with the
    parameters given through ``reset(td)``. The parameters not on the grid (the gyre's target) and the
    initial states are drawn per episode index from ``seed`` and shared by all cells
    (:meth:`~hyperrl.envs.ParametricEnv.shared_starts`), so every policy and every cell faces the same
    episodes (of ``max_steps`` steps, the env's own length by default). A ``transform`` (fresh: it is appended
    to this call's env) changes what the policy sees, e.g. :class:`hyperrl.estimation.NoisyParams`; the starts
    stay those of the bare env. Returns a TensorDict of batch
    ``(n_axis1, n_axis2)`` with ``return_mean``, ``return_std``, ``state_cost_mean``, ``length_mean``,
    ``returns`` ``(..., episodes)`` and the axis values.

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
    (name_1, values_1), (name_2, values_2) = list(grid.items())
    shape = (len(values_1), len(values_2))
    if 0 in shape:
        raise ValueError(f"the grid is empty: {name_1} has {shape[0]} values, {name_2} has {shape[1]}")
    n_cells = shape[0] * shape[1]
    env = make_env(env_cfg, batch_size=n_cells * episodes_per_cell, seed=seed, device=device, max_steps=max_steps)
    if transform is not None:
        env = TransformedEnv(env, transform)
    names = list(env.param_names)
    for name in (name_1, name_2):
        if name not in names:
            raise ValueError(f"{name!r} is not a parameter of {env_cfg.get('name')}; its parameters are {names}")
    mesh_1, mesh_2 = torch.meshgrid(values_1.double(), values_2.double(), indexing="ij")
    params = torch.full((n_cells, episodes_per_cell, env.params_dim), math.nan, dtype=torch.float64)
    params[..., names.index(name_1)] = mesh_1.reshape(-1, 1)
    params[..., names.index(name_2)] = mesh_2.reshape(-1, 1)
    with seeded_random_actions(seed, device) if policy is None else nullcontext():
        result = rollout_returns(rollout_from(env, policy, env.shared_starts(params).reshape(-1)))
    returns = result["return"].double().reshape(*shape, episodes_per_cell)
    return TensorDict(
        {
            name_1: mesh_1,
            name_2: mesh_2,
            "return_mean": returns.mean(-1),
            "return_std": returns.std(-1, unbiased=False),
            "state_cost_mean": result["state_cost"].double().reshape(*shape, -1).mean(-1),
            "length_mean": result["length"].double().reshape(*shape, -1).mean(-1),
            "returns": returns,
        },
        batch_size=shape,
    )

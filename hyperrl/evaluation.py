"""Evaluating policies: the training-time evaluation, re-evaluation of a finished run, and grids over mu.

This is the one place where policies are evaluated; the trainer, ``python -m hyperrl.evaluate`` and
``hyperrl.control`` import from here.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Mapping
from contextlib import contextmanager, nullcontext
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, Transform, TransformedEnv, set_exploration_type

from hyperrl.envs import SYSTEMS, make_env, resolve_system
from hyperrl.persistence import NewEpisodes, Progress
from hyperrl.policy import load_policy
from hyperrl.protocol import Protocol

# The random reference's own stream is its seed + this (the trainer's: the run's seed), apart from eval_seed's.
RANDOM_ACTIONS_OFFSET = 20_000

__all__ = [
    "episode_sums",
    "evaluate",
    "rollout_returns",
    "rollout_from",
    "eval_seed",
    "seeded_random_actions",
    "RANDOM_ACTIONS_OFFSET",
    "evaluate_run",
    "GridAxis",
    "DEFAULT_AXES",
    "DEFAULT_EPISODES_PER_CELL",
    "map_axes",
    "map_episodes_per_cell",
    "grid_values",
    "evaluate_grid",
]


def episode_sums(values: torch.Tensor, done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-episode sums of ``values`` ``(n_envs, T, k)`` for episodes that end in this batch.

    Every row starts a fresh episode at ``t = 0`` (the collector resets at each iteration). Returns
    ``(sums (n_episodes, k), lengths (n_episodes,), end_time (n_episodes,))``, ordered by when the
    episodes end (then by env index); an unfinished tail at the end of a row is left out.
    """
    n_envs, horizon = done.shape
    running = torch.cumsum(values, dim=1)  # (n, T, k)
    done_t, done_env = torch.nonzero(done.T, as_tuple=True)  # time-major order
    order = torch.argsort(done_env * horizon + done_t, stable=True)  # group by env to find predecessors
    env_sorted, t_sorted = done_env[order], done_t[order]
    first = torch.ones_like(env_sorted, dtype=torch.bool)
    first[1:] = env_sorted[1:] != env_sorted[:-1]
    prev_t = torch.where(first, torch.full_like(t_sorted, -1), torch.roll(t_sorted, 1))
    end_value = running[env_sorted, t_sorted]
    start_value = torch.where(first[:, None], torch.zeros_like(end_value), running[env_sorted, prev_t.clamp(min=0)])
    sums, lengths = end_value - start_value, t_sorted - prev_t
    back = torch.argsort(order)  # undo the env grouping: back to time-major order
    return sums[back], lengths[back], t_sorted[back]


def rollout_returns(rollout) -> dict[str, torch.Tensor]:
    """Return, state cost, action cost and length of each row's first episode of a ``(..., T)`` rollout."""
    done = rollout["next", "done"].squeeze(-1)
    alive = (torch.cumsum(done.int(), dim=-1) - done.int()) == 0  # up to and including the first done

    def total(key: str) -> torch.Tensor:
        value = rollout["next", key].squeeze(-1)
        return torch.where(alive, value, torch.zeros_like(value)).sum(-1)

    return {
        "return": total("reward"),
        "state_cost": total("state_cost"),
        "action_cost": total("action_cost"),
        "length": alive.sum(-1),
    }


@torch.no_grad()
def rollout_from(env: EnvBase, policy, start: TensorDictBase, callback=None) -> TensorDictBase:
    """One deterministic episode of ``env.max_steps`` steps per env, from ``env.reset(start)``.

    ``start`` holds what the reset takes (``params``, ``state``); ``callback(env, td)`` runs after each step
    but the last, as in ``env.rollout``.
    """
    # A copy: a reset returns (and the rollout then writes into) the TensorDict it is given, and a transformed
    # env would leave its rewritten params in it for the next rollout from the same start to read.
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return env.rollout(
            env.max_steps, policy, auto_reset=False, tensordict=env.reset(start.clone()), break_when_any_done=False,
            callback=callback,
        )  # fmt: skip


@torch.no_grad()
def evaluate(env: EnvBase, policy, seed: int) -> dict[str, torch.Tensor]:
    """One deterministic episode in each of the ``env.batch_size`` envs, the same episodes at every call.

    ``policy=None`` takes uniform random actions (the reference a learning curve must beat).
    """
    env.set_seed(seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.max_steps, policy, break_when_any_done=False)
    return rollout_returns(rollout)


# ---------------------------------------------------------------------------- a finished run
@contextmanager
def seeded_random_actions(seed: int, device: torch.device | str = "cpu") -> Iterator[None]:
    """Uniform random actions (``policy=None``) drawn from torch's global generator seeded from ``seed``.

    A fresh process seeds that generator at random (torch 2.13), so an unseeded random reference would differ
    from one process to the next. Its own stream: the caller's generator state is put back afterwards.
    """
    with torch.random.fork_rng(devices=[device] if torch.device(device).type == "cuda" else []):
        torch.manual_seed(int(seed) + RANDOM_ACTIONS_OFFSET)
        yield


def random_policy_return(eval_env: EnvBase, seed: int, device: torch.device | str = "cpu") -> float:
    """The mean evaluation return of uniform random actions: the reference every agent of the env is compared to.

    Its own RNG stream (:func:`seeded_random_actions`): the same reference for every agent of a training seed,
    and no effect on training.
    """
    with seeded_random_actions(seed, device):
        return float(evaluate(eval_env, None, eval_seed(seed))["return"].mean())


def evaluate_when_due(
    eval_env: EnvBase, actor: Any, seed: int, progress: Progress, protocol: Protocol, episodes: NewEpisodes
) -> dict[str, float]:
    """Evaluate ``actor`` when the new ``episodes`` cross a multiple of ``eval_every``, and after the last one.

    Returns the evaluation's ``metrics.csv`` columns (empty when none was due) and records it in ``progress``.
    Both training loops evaluate by this rule, on the evaluation env of seed :func:`eval_seed`.
    """
    every = protocol.eval_every
    crossed = episodes.first // every < progress.episodes // every
    final = progress.episodes >= protocol.total_episodes
    if not episodes.count or not (crossed or final):
        return {}
    returns = evaluate(eval_env, actor, seed)
    columns = {
        "eval_return_mean": float(returns["return"].mean()),
        "eval_return_std": float(returns["return"].std(unbiased=False)),
    }
    progress.evaluations.append(
        {"episode": progress.episodes, **columns, "eval_state_cost": float(returns["state_cost"].mean())}
    )
    return columns


def eval_seed(seed: int) -> int:
    """The evaluation env's own seed stream for training seed ``seed`` (re-seeded before every evaluation)."""
    return int(seed) + 10_000


def evaluate_run(run_dir: str | Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Re-evaluate the final actor of ``run_dir`` on the run's own evaluation episodes.

    Its ``return_mean`` is the run's last ``eval_return_mean`` (``metrics.csv``): the test that the policy
    file holds the policy that was trained.
    """
    run_dir = Path(run_dir)
    config_path = run_dir / "config.yaml"
    if not config_path.exists():
        raise FileNotFoundError(f"{run_dir} holds no config.yaml")
    config = OmegaConf.to_container(OmegaConf.load(config_path), resolve=True)
    policy = load_policy(run_dir, device=device)
    protocol = config["protocol"]
    seed = eval_seed(config["seed"])
    env = make_env(
        config["env"],
        batch_size=int(protocol["eval_episodes"]),
        seed=seed,
        device=device,
        max_steps=protocol.get("max_steps"),
    )
    result = evaluate(env, policy, seed)
    returns = result["return"].double()
    return {
        "env": config["env"]["name"],
        "agent": config["agent"]["name"],
        "seed": int(config["seed"]),
        "episodes": returns.numel(),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std(unbiased=False)),
        "returns": returns.tolist(),
        "state_cost_mean": float(result["state_cost"].double().mean()),
    }


# ---------------------------------------------------------------------------- grids over mu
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

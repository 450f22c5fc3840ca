"""Evaluating policies: the training-time evaluation, re-evaluation of a finished run, and grids over mu.

This is the one place where policies are evaluated; the trainer, ``python -m hyperrl.evaluate`` and
``hyperrl.control`` import from here.
"""

from __future__ import annotations

import torch
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

__all__ = ["episode_sums", "evaluate", "rollout_returns"]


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
def evaluate(env: EnvBase, policy, seed: int) -> dict[str, torch.Tensor]:
    """One deterministic episode in each of the ``env.batch_size`` envs, the same episodes at every call.

    ``policy=None`` takes uniform random actions (the reference a learning curve must beat).
    """
    env.set_seed(seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.max_steps, policy, break_when_any_done=False)
    return rollout_returns(rollout)

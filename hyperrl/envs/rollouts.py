"""Reading the envs' rollouts: one deterministic episode per row from given starts, and each row's first-episode sums.

Every layer that rolls out a policy (evaluation, estimation, optimal control) reads rollouts through these two.
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

__all__ = ["rollout_from", "rollout_returns"]


def rollout_returns(rollout) -> dict[str, torch.Tensor]:
    """Return, state cost, action cost and length of each row's first episode of a ``(..., T)`` rollout, and
    ``terminated``: whether that episode ended by the system's termination (the gyre's goal), not the time limit."""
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
        "terminated": (rollout["next", "terminated"].squeeze(-1) & alive).any(-1),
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

"""The optimisers of a replay-buffer agent, one per loss term: a leaf that the families and the agent both use."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass

import torch

__all__ = ["Optimizers"]


@dataclass(frozen=True)
class Optimizers:
    """One optimiser per loss term of an agent, named as the terms of :meth:`Agent.policy_losses`.

    Iterating yields them in the order checkpoints store them: actor, critic and, for SAC, alpha.
    """

    actor: torch.optim.Optimizer
    critic: torch.optim.Optimizer
    alpha: torch.optim.Optimizer | None = None  # SAC's entropy coefficient, log(alpha)

    def __iter__(self) -> Iterator[torch.optim.Optimizer]:
        return iter([opt for opt in (self.actor, self.critic, self.alpha) if opt is not None])

    def __len__(self) -> int:
        return 2 + (self.alpha is not None)

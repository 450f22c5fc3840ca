"""SAC (Haarnoja et al. 2018): the loss and the update of HypeRL-SAC and SAC.

A ``TanhNormal`` policy that explores by sampling, twin soft critics, and automatic entropy tuning towards the target
entropy ``-dim(action)``; the actor and the entropy coefficient step with every critic step (``policy_delay = 1``).
"""

from __future__ import annotations

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import Bounded
from torchrl.objectives import SACLoss, SoftUpdate

from hyperrl.agents.config import AgentConfig
from hyperrl.agents.optimizers import Optimizers
from hyperrl.agents.td3 import step

__all__ = ["make_loss", "critic_loss", "policy_losses", "update"]


def make_loss(
    actor: TensorDictModule, critics: list[TensorDictModule], config: AgentConfig, action_spec: Bounded, device
) -> tuple[TensorDictModule, SACLoss]:
    """The exploration policy (the ``TanhNormal`` policy, sampling) and the SAC loss of two critic modules."""
    exploration = actor.stochastic_actor  # samples under the collector's ExplorationType.RANDOM
    loss = SACLoss(
        actor_network=actor.stochastic_actor,
        qvalue_network=critics,
        num_qvalue_nets=2,
        loss_function=config.loss_function,
        alpha_init=float(config.alpha_init),
        fixed_alpha=False,  # automatic entropy tuning towards the target entropy -dim(action)
        target_entropy="auto",
        action_spec=action_spec,
        deactivate_vmap=bool(config.deactivate_vmap),
    )
    return exploration, loss


def critic_loss(loss_module: SACLoss, batch: TensorDictBase) -> torch.Tensor:
    """The twin soft critics' TD loss."""
    return loss_module.qvalue_v2_loss(batch)[0]


def policy_losses(loss_module: SACLoss, batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """``actor`` and ``alpha``, the entropy coefficient's loss on the same sampled actions' log-probabilities
    (detached), as in ``SACLoss.forward``."""
    actor_loss, metadata = loss_module.actor_loss(batch)
    return {"actor": actor_loss, "alpha": loss_module.alpha_loss(metadata["log_prob"]).mean()}


def update(
    loss_module: SACLoss, target_updater: SoftUpdate, optimizers: Optimizers, batch: TensorDictBase, update_actor: bool
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """One critic step, then (``update_actor``: every call at ``policy_delay = 1``) one step of the actor, of
    log(alpha) and of the targets.

    The policy losses are computed after the critic step, as in CleanRL's SAC; they reach disjoint parameters.
    Returns the detached critic and actor losses (``None`` without an actor step).
    """
    loss = critic_loss(loss_module, batch)
    step(optimizers.critic, loss)
    if not update_actor:
        return loss.detach(), None
    terms = policy_losses(loss_module, batch)
    step(optimizers.actor, terms["actor"])
    step(optimizers.alpha, terms["alpha"])
    target_updater.step()
    return loss.detach(), terms["actor"].detach()

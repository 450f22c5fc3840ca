"""A plain-PyTorch TD3 update for the networks of :mod:`hyperrl.nets`, to time ``hyperrl``'s update against.

This is the update of Fujimoto et al.'s reference TD3 (and of the HypeRL paper's code), written with
nothing but ``nn.Module``, ``copy.deepcopy`` targets, ``torch.optim.Adam`` and ``torch._foreach`` soft
updates, but for the *same* ``nn.Module`` classes that ``hyperrl.agents.build_agent`` wraps
(:class:`~hyperrl.nets.HyperActor` / :class:`~hyperrl.nets.HyperCritic` or
:class:`~hyperrl.nets.MLPActor` / :class:`~hyperrl.nets.MLPCritic`). Only the update machinery
differs from ``hyperrl.agents.base.Agent.update`` (TensorDict + ``TD3Loss`` + ``SoftUpdate``):

- critic: ``y = r + gamma (1 - terminated) min(Q1'(s', a'), Q2'(s', a'))`` with
  ``a' = clamp(pi'(s') + clamp(N(0, policy_noise), -noise_clip, noise_clip), low, high)``;
  loss ``l(Q1(s, a), y) + l(Q2(s, a), y)``, ``l`` = MSE (``"l2"``) or Huber (``"smooth_l1"``);
- actor (every ``policy_delay``-th update): ``-Q1(s, pi(s)).mean()``, the critic's parameters frozen
  (``requires_grad_(False)``, as Spinning Up does) so that no critic weight gradients are computed;
  TorchRL's ``TD3Loss`` does the same with detached critic parameters;
- targets: ``p' <- (1 - tau) p' + tau p`` with one ``torch._foreach_lerp_``.

:meth:`PlainTD3.from_agent` copies the weights (online and target) of a built ``hyperrl`` agent, so
the two implementations compute the same numbers (``benchmarks/updates.py --check`` verifies it).
"""

from __future__ import annotations

import copy
from collections.abc import Mapping

import torch
import torch.nn.functional as F
from tensordict import TensorDictBase
from torch import nn

from hyperrl.agents import Agent, AgentConfig
from hyperrl.nets import HyperActor, HyperCritic, MLPActor, MLPCritic

__all__ = ["PlainTD3", "make_networks", "batch_tensors"]

Batch = Mapping[str, torch.Tensor]


def make_networks(
    cfg: AgentConfig, obs_dim: int, params_dim: int, action_dim: int
) -> tuple[nn.Module, nn.Module, nn.Module]:
    """Actor and two critics of agent config ``cfg``: the modules ``hyperrl.agents`` builds, unwrapped."""
    if cfg.arch == "hyper":
        kwargs = dict(hidden=int(cfg.hidden[0]), embedding=tuple(cfg.embedding), blocks_per_stage=cfg.blocks_per_stage)
        actor: nn.Module = HyperActor(obs_dim, params_dim, action_dim, **kwargs)
        critics = [HyperCritic(obs_dim, params_dim, action_dim, **kwargs) for _ in range(2)]
    else:
        in_dim = obs_dim + (params_dim if cfg.use_params else 0)
        actor = MLPActor(in_dim, action_dim, tuple(cfg.hidden))
        critics = [MLPCritic(in_dim + action_dim, tuple(cfg.hidden)) for _ in range(2)]
    return actor, critics[0], critics[1]


def batch_tensors(batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """The plain tensors of a replay batch with ``hyperrl.training.train.BUFFER_KEYS``."""
    return {
        "observation": batch["observation"],
        "params": batch["params"],
        "action": batch["action"],
        "next_observation": batch["next", "observation"],
        "next_params": batch["next", "params"],
        "reward": batch["next", "reward"],
        "terminated": batch["next", "terminated"],
    }


def _module_state(params: TensorDictBase) -> dict[str, torch.Tensor]:
    """A ``TensorDictModule``'s parameters (``module.<name>``) as an ``nn.Module`` state dict (``<name>``)."""
    flat = params.flatten_keys(".")
    return {k.removeprefix("module."): v.detach().clone() for k, v in flat.items()}


class PlainTD3:
    """TD3 update in plain PyTorch (Fujimoto et al. 2018), for any actor/critic ``nn.Module`` pair.

    Args:
        actor: ``actor(*context) -> action in [-1, 1]`` (``tanh`` output).
        critic1, critic2: ``critic(*context, action) -> (B, 1)``.
        cfg: learning rates, ``gamma``, ``tau``, ``policy_noise``, ``noise_clip``, ``loss_function``,
            ``use_params`` of an :class:`~hyperrl.agents.AgentConfig`.
        action_low, action_high: the action bounds (target actions are clamped to them).
        adam_kwargs: extra ``torch.optim.Adam`` keywords (e.g. ``{"fused": True}``).
    """

    def __init__(
        self,
        actor: nn.Module,
        critic1: nn.Module,
        critic2: nn.Module,
        cfg: AgentConfig,
        action_low: torch.Tensor,
        action_high: torch.Tensor,
        adam_kwargs: Mapping[str, object] | None = None,
    ) -> None:
        self.actor = actor
        self.critics = nn.ModuleList([critic1, critic2])
        self.actor_target = copy.deepcopy(actor).requires_grad_(False)
        self.critics_target = copy.deepcopy(self.critics).requires_grad_(False)
        adam_kwargs = dict(adam_kwargs or {})
        self.actor_optimizer = torch.optim.Adam(self.actor.parameters(), lr=cfg.actor_lr, **adam_kwargs)
        self.critic_optimizer = torch.optim.Adam(self.critics.parameters(), lr=cfg.critic_lr, **adam_kwargs)
        self.gamma, self.tau = float(cfg.gamma), float(cfg.tau)
        self.policy_noise, self.noise_clip = float(cfg.policy_noise), float(cfg.noise_clip)
        self.use_params = bool(cfg.use_params)
        self.loss_fn = {"l2": F.mse_loss, "smooth_l1": F.smooth_l1_loss, "l1": F.l1_loss}[cfg.loss_function]
        self.action_low, self.action_high = action_low, action_high
        self._online = list(self.actor.parameters()) + list(self.critics.parameters())
        self._target = list(self.actor_target.parameters()) + list(self.critics_target.parameters())

    @classmethod
    def from_agent(
        cls, agent: Agent, dims: tuple[int, int, int], adam_kwargs: Mapping[str, object] | None = None
    ) -> PlainTD3:
        """Fresh modules of ``agent``'s classes holding copies of its online and target weights.

        ``dims`` is ``(obs_dim, params_dim, action_dim)`` of the env the agent was built for.
        """
        loss = agent.loss
        actor, critic1, critic2 = make_networks(agent.config, *dims)
        actor.load_state_dict(_module_state(loss.actor_network_params))
        for i, critic in enumerate((critic1, critic2)):
            critic.load_state_dict(_module_state(loss.qvalue_network_params[i]))
        device = loss.min_action.device
        plain = cls(
            actor.to(device),
            critic1.to(device),
            critic2.to(device),
            agent.config,
            loss.min_action.detach().clone(),
            loss.max_action.detach().clone(),
            adam_kwargs,
        )
        plain.actor_target.load_state_dict(_module_state(loss.target_actor_network_params))
        for i, critic in enumerate(plain.critics_target):
            critic.load_state_dict(_module_state(loss.target_qvalue_network_params[i]))
        return plain

    def _context(self, obs: torch.Tensor, params: torch.Tensor) -> tuple[torch.Tensor, ...]:
        return (obs, params) if self.use_params else (obs,)

    def critic_loss(self, b: Batch, noise: torch.Tensor | None = None) -> torch.Tensor:
        """``l(Q1(s, a), y) + l(Q2(s, a), y)``; ``noise`` (``None``: drawn) is the target smoothing noise."""
        if noise is None:
            noise = (torch.randn_like(b["action"]) * self.policy_noise).clamp(-self.noise_clip, self.noise_clip)
        with torch.no_grad():
            next_ctx = self._context(b["next_observation"], b["next_params"])
            next_action = (self.actor_target(*next_ctx) + noise).clamp(self.action_low, self.action_high)
            q1_t, q2_t = (critic(*next_ctx, next_action) for critic in self.critics_target)
            target = b["reward"] + self.gamma * (~b["terminated"]) * torch.min(q1_t, q2_t)
        ctx = self._context(b["observation"], b["params"])
        q1, q2 = (critic(*ctx, b["action"]) for critic in self.critics)
        return self.loss_fn(q1, target) + self.loss_fn(q2, target)

    def actor_loss(self, b: Batch) -> torch.Tensor:
        """``-Q1(s, pi(s)).mean()`` (call with the critic frozen to skip its weight gradients)."""
        ctx = self._context(b["observation"], b["params"])
        return -self.critics[0](*ctx, self.actor(*ctx)).mean()

    def soft_update(self) -> None:
        """``p' <- p' + tau (p - p')`` for all actor and critic parameters, in one foreach call."""
        with torch.no_grad():
            torch._foreach_lerp_(self._target, self._online, self.tau)

    def update(self, b: Batch, update_actor: bool) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One TD3 update: critic step; if ``update_actor``, actor step and soft target update."""
        critic_loss = self.critic_loss(b)
        self.critic_optimizer.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_optimizer.step()
        if not update_actor:
            return critic_loss.detach(), None
        critic = self.critics[0]
        critic.requires_grad_(False)
        actor_loss = self.actor_loss(b)
        self.actor_optimizer.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_optimizer.step()
        critic.requires_grad_(True)
        self.soft_update()
        return critic_loss.detach(), actor_loss.detach()

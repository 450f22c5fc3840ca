"""An agent of the replay-buffer families: its actor, twin critics, exploration, loss, optimisers and update.

:func:`build_agent` wires the pieces of a TD3 agent (:mod:`hyperrl.agents.td3`) or a SAC agent
(:mod:`hyperrl.agents.sac`) from its :class:`~hyperrl.agents.config.AgentConfig`; :meth:`Agent.update` is one
gradient update of its family. The SHAC agents, which learn through the physics, are built by
:func:`hyperrl.agents.shac.build_shac_agent` from the same actor builder (:func:`build_actor`).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.objectives import SACLoss, SoftUpdate, TD3Loss, ValueEstimators

import hyperrl.agents.sac as sac
import hyperrl.agents.td3 as td3
from hyperrl.agents.config import AgentConfig, agent_config
from hyperrl.agents.optimizers import Optimizers
from hyperrl.nets import (
    DeterministicPolicy,
    hyper_actor,
    hyper_critic,
    hyper_gaussian_actor,
    mlp_actor,
    mlp_critic,
    mlp_gaussian_actor,
    tanh_normal_actor,
)
from hyperrl.nets.precision import set_precision

__all__ = ["Agent", "Optimizers", "ForeachSoftUpdate", "build_agent", "build_actor", "make_critics", "env_dims"]

# The replay-buffer families, by AgentConfig.algorithm: each module has make_loss, critic_loss, policy_losses, update.
FAMILIES = {"td3": td3, "sac": sac}


class ForeachSoftUpdate(SoftUpdate):
    """``SoftUpdate`` whose step is one ``torch._foreach_lerp_`` over every (target, source) pair.

    The same ``lerp_`` per tensor as TorchRL's step, bit for bit, in one kernel launch instead of a
    TensorDict traversal per parameter set. The pairs are collected at the first step; loading a state
    dict copies into the same tensors, so they stay valid.

    Example:
        >>> from hyperrl.agents import build_agent
        >>> from hyperrl.envs import GyreEnv
        >>> agent = build_agent("td3", GyreEnv(batch_size=[2], seed=0), {"hidden": [8, 8]})
        >>> type(agent.target_updater).__name__
        'ForeachSoftUpdate'
        >>> agent.target_updater.step()  # target <- target + tau (online - target), every tensor at once
    """

    _pairs: tuple[list[torch.Tensor], list[torch.Tensor]] | None = None

    def step(self) -> None:
        if self._pairs is None:
            if not self.initialized:
                raise RuntimeError(f"{type(self).__name__} must be initialized (init_()) before calling step()")
            targets, sources = [], []
            for key, source in self._sources.items(True, True):
                key = key if isinstance(key, tuple) else (key,)
                targets.append(self._targets[("target_" + key[0], *key[1:])].data)
                sources.append(source.data)
            self._pairs = (targets, sources)
        torch._foreach_lerp_(*self._pairs, 1 - self.eps)


@dataclass
class Agent:
    """The pieces of an agent, ready for a TorchRL ``Collector`` and the update loop.

    ``actor`` is the deterministic policy: what is evaluated and saved to ``actor.pt`` (SAC: a
    :class:`~hyperrl.nets.DeterministicPolicy`, ``tanh(loc)``). ``exploration_policy`` is what collects
    (TD3: the actor plus Gaussian noise; SAC: the ``TanhNormal`` policy itself, sampling).
    """

    name: str
    config: AgentConfig
    actor: TensorDictModule
    exploration_policy: TensorDictSequential
    critics: list[TensorDictModule]
    loss: TD3Loss | SACLoss
    target_updater: SoftUpdate

    def optimizers(self) -> Optimizers:
        """Adam for the actor (and its hypernetwork), for both critics and, for SAC, for log(alpha)."""
        actor_params = list(self.loss.actor_network_params.flatten_keys().values())
        critic_params = list(self.loss.qvalue_network_params.flatten_keys().values())
        # The fused kernel: +18-28% hyperl updates/s on CPU (benchmarks/updates.py), same maths.
        fused = all(p.dtype in (torch.float32, torch.float64) for p in actor_params + critic_params)
        alpha = None
        if self.config.algorithm == "sac":
            alpha = torch.optim.Adam([self.loss.log_alpha], lr=self.config.alpha_lr)
        return Optimizers(
            actor=torch.optim.Adam(actor_params, lr=self.config.actor_lr, fused=fused),
            critic=torch.optim.Adam(critic_params, lr=self.config.critic_lr, fused=fused),
            alpha=alpha,
        )

    def critic_loss(self, batch: TensorDictBase) -> torch.Tensor:
        """The twin critics' TD loss on ``batch`` (:func:`hyperrl.agents.td3.critic_loss` or SAC's)."""
        return FAMILIES[self.config.algorithm].critic_loss(self.loss, batch)

    def policy_losses(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """The losses of a policy step, keyed by the :class:`Optimizers` field that minimises each."""
        return FAMILIES[self.config.algorithm].policy_losses(self.loss, batch)

    def update(
        self, optimizers: Optimizers, batch: TensorDictBase, update_actor: bool
    ) -> tuple[torch.Tensor, torch.Tensor | None]:
        """One gradient update on ``batch``: :func:`hyperrl.agents.td3.update` or :func:`hyperrl.agents.sac.update`.

        Returns the detached critic and actor losses (``None`` without an actor step).
        """
        return FAMILIES[self.config.algorithm].update(self.loss, self.target_updater, optimizers, batch, update_actor)


def _net_kwargs(cfg: AgentConfig) -> dict[str, Any]:
    return dict(hidden=int(cfg.hidden[0]), embedding=tuple(cfg.embedding), blocks_per_stage=cfg.blocks_per_stage)


def _context(cfg: AgentConfig, obs_dim: int, params_dim: int) -> tuple[list[str], int]:
    """The keys an MLP reads and their total width."""
    keys = ["observation", "params"] if cfg.use_params else ["observation"]
    return keys, obs_dim + (params_dim if cfg.use_params else 0)


def build_actor(cfg: AgentConfig, obs_dim: int, params_dim: int, action_dim: int) -> TensorDictModule:
    """The deterministic actor of ``cfg``, freshly initialised: ``(observation[, params]) -> action``.

    SAC (and SHAC with ``stochastic_actor``): a :class:`~hyperrl.nets.DeterministicPolicy` (``action = tanh(loc)``)
    around the ``TanhNormal`` policy, which is its ``stochastic_actor`` and shares its parameters.

    Example:
        >>> from hyperrl.agents import AGENTS, build_actor
        >>> type(build_actor(AGENTS["sac"], 3, 4, 2)).__name__, build_actor(AGENTS["sac"], 3, 4, 2).in_keys
        ('DeterministicPolicy', ['observation', 'params'])
    """
    keys, in_dim = _context(cfg, obs_dim, params_dim)
    params_dim = params_dim if cfg.use_params else 0  # a hypernetwork of the observation alone
    if cfg.algorithm == "sac" or cfg.stochastic_actor:
        if cfg.arch == "hyper":
            gaussian = hyper_gaussian_actor(obs_dim, params_dim, action_dim, **_net_kwargs(cfg))
        else:
            gaussian = mlp_gaussian_actor(keys, in_dim, action_dim, cfg.hidden)
        return DeterministicPolicy(tanh_normal_actor(gaussian))
    if cfg.arch == "hyper":
        return hyper_actor(obs_dim, params_dim, action_dim, **_net_kwargs(cfg))
    return mlp_actor(keys, in_dim, action_dim, cfg.hidden)


def make_critics(cfg: AgentConfig, obs_dim: int, params_dim: int, action_dim: int) -> list[TensorDictModule]:
    if cfg.arch == "hyper":
        params_dim = params_dim if cfg.use_params else 0
        return [hyper_critic(obs_dim, params_dim, action_dim, **_net_kwargs(cfg)) for _ in range(2)]
    keys, in_dim = _context(cfg, obs_dim, params_dim)
    return [mlp_critic(keys, in_dim + action_dim, cfg.hidden) for _ in range(2)]


def env_dims(env: EnvBase) -> tuple[int, int, int]:
    """``(observation, params, action)`` widths of a parametric env."""
    obs_spec = env.observation_spec
    return (
        obs_spec["observation"].shape[-1],
        obs_spec["params"].shape[-1],
        env.action_spec_unbatched.shape[-1],
    )


def build_agent(
    name: str,
    env: EnvBase,
    cfg: Mapping[str, Any] | AgentConfig | None = None,
    device: torch.device | str | None = None,
    precision: str = "fp32",
) -> Agent:
    """Build agent ``name`` (a key of :data:`AGENTS`) for ``env``, with ``cfg`` overriding its defaults.

    ``precision`` is the networks' matmul precision (:mod:`hyperrl.nets.precision`): ``"fp32"``, ``"bf16"``
    or ``"bf16-matmul"``.

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> from hyperrl.agents import build_agent
        >>> env = GyreEnv(batch_size=[4], seed=0)
        >>> agent = build_agent("hyperl", env, {"hidden": [32], "embedding": [32, 32, 32]})
        >>> td = agent.exploration_policy(env.reset())
        >>> td["action"].shape
        torch.Size([4, 2])
    """
    config = agent_config(name, cfg)
    if config.algorithm == "shac":
        raise ValueError(f"agent {name!r} learns through the physics: build it with agents.shac.build_shac_agent")
    device = torch.device(device) if device is not None else env.device
    dims = env_dims(env)
    actor, critics = build_actor(config, *dims), make_critics(config, *dims)
    actor, critics = actor.to(device), [c.to(device) for c in critics]
    for network in (actor, *critics):  # before the loss copies them
        set_precision(network, precision)
    action_spec = env.action_spec_unbatched.to(device)

    # Two critic modules (not one) so that the loss keeps each critic's own initialisation instead of
    # re-drawing both uniformly between the min and max of the first (which ruins the hypernet init).
    exploration, loss = FAMILIES[config.algorithm].make_loss(actor, critics, config, action_spec, device)
    loss.make_value_estimator(ValueEstimators.TD0, gamma=float(config.gamma))
    # The loss stacks the two critics' parameters into new tensors; point each critic module at its
    # slice so that ``agent.critics`` always evaluates the trained weights. (The actor's parameters are
    # shared with the loss as they are.)
    critic_weights = loss.qvalue_network_params.detach()
    for i, critic in enumerate(critics):
        critic_weights[i].to_module(critic)
    target_updater = ForeachSoftUpdate(loss, tau=float(config.tau))
    return Agent(name, config, actor, exploration, critics, loss, target_updater)

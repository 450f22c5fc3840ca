"""HypeRL-TD3 and the four TD3 baselines: actor, twin critics, exploration and ``TD3Loss``.

Each agent is one entry of :data:`AGENTS`. A new agent is a new entry (and, for Hydra, a yaml file
in ``conf/agent/``); :func:`build_agent` does the wiring for all of them.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import torch
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss, ValueEstimators

from hyperrl.nets import hyper_actor, hyper_critic, mlp_actor, mlp_critic

__all__ = ["AgentConfig", "Agent", "AGENTS", "build_agent", "build_actor", "env_dims", "SingleCriticActorTD3Loss"]


@dataclass(frozen=True)
class AgentConfig:
    """Everything that distinguishes one agent from another. Hydra's ``conf/agent/*.yaml`` mirror it."""

    arch: str = "mlp"  # "mlp" or "hyper"
    use_params: bool = True  # False: the policy and critics see the observation only (td3_nomu)
    hidden: tuple[int, ...] = (256, 256)  # MLP hidden widths; for "hyper" only hidden[0] is used
    embedding: tuple[int, ...] = (256, 512, 1024)  # hypernetwork stage widths
    blocks_per_stage: int = 2
    loss_function: str = "l2"  # "l2" (MSE) or "smooth_l1" (Huber)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    gamma: float = 0.99
    tau: float = 0.005
    policy_delay: int = 2
    exploration_sigma: float = 0.1
    policy_noise: float = 0.2  # target policy smoothing, absolute action units
    noise_clip: float = 0.5
    deactivate_vmap: bool = True  # hyperl: 1.09-1.14x faster on CPU; MLPs: a tie (benchmarks/updates.py)

    @classmethod
    def from_mapping(cls, base: AgentConfig, overrides: Mapping[str, Any] | None) -> AgentConfig:
        if not overrides:
            return base
        known = {f.name for f in fields(cls)}
        unknown = set(overrides) - known - {"name"}
        if unknown:
            raise ValueError(f"agent config: unknown keys {sorted(unknown)}; known keys are {sorted(known)}")
        values = {k: tuple(v) if isinstance(v, list | tuple) else v for k, v in overrides.items() if k in known}
        return replace(base, **values)

    def validate(self) -> None:
        if self.arch not in ("mlp", "hyper"):
            raise ValueError(f"agent config: arch must be 'mlp' or 'hyper', got {self.arch!r}")
        if self.loss_function not in ("l2", "smooth_l1", "l1"):
            raise ValueError(
                f"agent config: loss_function must be 'l2', 'smooth_l1' or 'l1', got {self.loss_function!r}"
            )
        if not self.hidden or any(int(w) < 1 for w in self.hidden):
            raise ValueError(f"agent config: hidden widths must be positive, got {self.hidden}")
        if self.arch == "hyper" and (not self.embedding or any(int(w) < 1 for w in self.embedding)):
            raise ValueError(f"agent config: embedding widths must be positive, got {self.embedding}")
        for name in ("actor_lr", "critic_lr", "tau"):
            if not getattr(self, name) > 0:
                raise ValueError(f"agent config: {name} must be positive, got {getattr(self, name)}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"agent config: gamma must be in [0, 1], got {self.gamma}")
        if int(self.policy_delay) < 1:
            raise ValueError(f"agent config: policy_delay must be >= 1, got {self.policy_delay}")


AGENTS: dict[str, AgentConfig] = {
    # Reference-code learning rates are 5e-5 (critic) and 1e-6 (actor) at the paper's widths; see README.
    "hyperl": AgentConfig(arch="hyper", hidden=(256,), loss_function="smooth_l1", actor_lr=1e-4, critic_lr=3e-4),
    "td3": AgentConfig(),
    "td3_huber": AgentConfig(loss_function="smooth_l1"),
    "td3_2layers": AgentConfig(hidden=(256,)),
    "td3_nomu": AgentConfig(use_params=False),
    # Learning-rate sensitivity rows of the CPU study: each agent with the other's learning rates.
    "td3_hyperl_lr": AgentConfig(actor_lr=1e-4, critic_lr=3e-4),
    "hyperl_ref_lr": AgentConfig(arch="hyper", hidden=(256,), loss_function="smooth_l1", actor_lr=1e-6, critic_lr=5e-5),
}


class SingleCriticActorTD3Loss(TD3Loss):
    """``TD3Loss`` whose actor loss evaluates only the first critic, as in Fujimoto et al. (2018).

    TorchRL's actor loss runs both critics and keeps ``Q1``; evaluating ``Q2`` there is pure overhead,
    which for hypernetwork critics is a sizeable share of the update (``benchmarks/updates.py``).
    The gradient is identical.
    """

    def actor_loss(self, tensordict):
        weights = self._maybe_get_priority_weight(tensordict)
        td = tensordict.select(*self.actor_network.in_keys, strict=False)
        with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
            td = self.actor_network(td)
        td = td.select(*self.qvalue_network.in_keys, strict=False)
        with self._cached_detach_qvalue_network_params[0].to_module(self.qvalue_network, preserve_module_state=False):
            q1 = self.qvalue_network(td).get(self.tensor_keys.state_action_value).squeeze(-1)
        loss_actor = self._reduce_loss(-q1, tensordict=tensordict, weights=weights)
        return loss_actor, {"state_action_value_actor": q1.detach()}


@dataclass
class Agent:
    """The pieces of a TD3-family agent, ready for a TorchRL ``Collector`` and update loop."""

    name: str
    config: AgentConfig
    actor: TensorDictModule
    exploration_policy: TensorDictSequential
    critics: list[TensorDictModule]
    loss: TD3Loss
    target_updater: SoftUpdate

    def optimizers(self) -> tuple[torch.optim.Optimizer, torch.optim.Optimizer]:
        """Adam for the actor (and its hypernetwork) and for both critics."""
        actor_params = list(self.loss.actor_network_params.flatten_keys().values())
        critic_params = list(self.loss.qvalue_network_params.flatten_keys().values())
        # The fused kernel: +18-28% hyperl updates/s on CPU (benchmarks/updates.py), same maths.
        fused = all(p.dtype in (torch.float32, torch.float64) for p in actor_params + critic_params)
        return (
            torch.optim.Adam(actor_params, lr=self.config.actor_lr, fused=fused),
            torch.optim.Adam(critic_params, lr=self.config.critic_lr, fused=fused),
        )


def _net_kwargs(cfg: AgentConfig) -> dict[str, Any]:
    return dict(hidden=int(cfg.hidden[0]), embedding=tuple(cfg.embedding), blocks_per_stage=cfg.blocks_per_stage)


def _context(cfg: AgentConfig, obs_dim: int, params_dim: int) -> tuple[list[str], int]:
    """The keys an MLP reads and their total width."""
    keys = ["observation", "params"] if cfg.use_params else ["observation"]
    return keys, obs_dim + (params_dim if cfg.use_params else 0)


def build_actor(cfg: AgentConfig, obs_dim: int, params_dim: int, action_dim: int) -> TensorDictModule:
    """The deterministic actor of ``cfg``, freshly initialised: ``(observation[, params]) -> action``."""
    if cfg.arch == "hyper":
        if not cfg.use_params:
            raise ValueError("agent config: a hypernetwork agent needs params (use_params=true)")
        return hyper_actor(obs_dim, params_dim, action_dim, **_net_kwargs(cfg))
    keys, in_dim = _context(cfg, obs_dim, params_dim)
    return mlp_actor(keys, in_dim, action_dim, cfg.hidden)


def _make_critics(cfg: AgentConfig, obs_dim: int, params_dim: int, action_dim: int) -> list[TensorDictModule]:
    if cfg.arch == "hyper":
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
) -> Agent:
    """Build agent ``name`` (a key of :data:`AGENTS`) for ``env``, with ``cfg`` overriding its defaults.

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> from hyperrl.agents import build_agent
        >>> env = GyreEnv(batch_size=[4], seed=0)
        >>> agent = build_agent("hyperl", env, {"hidden": [32], "embedding": [32, 32, 32]})
        >>> td = agent.exploration_policy(env.reset())
        >>> td["action"].shape
        torch.Size([4, 2])
    """
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {sorted(AGENTS)}")
    config = cfg if isinstance(cfg, AgentConfig) else AgentConfig.from_mapping(AGENTS[name], cfg)
    config.validate()
    device = torch.device(device) if device is not None else env.device
    dims = env_dims(env)
    actor, critics = build_actor(config, *dims), _make_critics(config, *dims)
    actor, critics = actor.to(device), [c.to(device) for c in critics]
    action_spec = env.action_spec_unbatched.to(device)

    exploration = TensorDictSequential(
        actor,
        AdditiveGaussianModule(
            spec=action_spec,
            sigma_init=float(config.exploration_sigma),
            sigma_end=float(config.exploration_sigma),
            annealing_num_steps=1,
            device=device,
        ),
    )
    # Two critic modules (not one) so that TD3Loss keeps each critic's own initialisation instead of
    # re-drawing both uniformly between the min and max of the first (which ruins the hypernet init).
    loss = SingleCriticActorTD3Loss(
        actor_network=actor,
        qvalue_network=critics,
        action_spec=action_spec,
        num_qvalue_nets=2,
        loss_function=config.loss_function,
        policy_noise=float(config.policy_noise),
        noise_clip=float(config.noise_clip),
        deactivate_vmap=bool(config.deactivate_vmap),
    )
    loss.make_value_estimator(ValueEstimators.TD0, gamma=float(config.gamma))
    # The loss stacks the two critics' parameters into new tensors; point each critic module at its
    # slice so that ``agent.critics`` always evaluates the trained weights. (The actor's parameters are
    # shared with the loss as they are.)
    critic_weights = loss.qvalue_network_params.detach()
    for i, critic in enumerate(critics):
        critic_weights[i].to_module(critic)
    target_updater = SoftUpdate(loss, tau=float(config.tau))
    return Agent(name, config, actor, exploration, critics, loss, target_updater)

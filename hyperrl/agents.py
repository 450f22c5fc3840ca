"""The agents: actor, twin critics, exploration, loss and optimisers of each.

Two families share one :class:`Agent` and one training loop:

- TD3 (``algorithm="td3"``): HypeRL-TD3 and the four TD3 baselines, a deterministic actor explored with
  Gaussian noise, ``TD3Loss``, the actor updated every ``policy_delay``-th step;
- SAC (``algorithm="sac"``): HypeRL-SAC and SAC, a ``TanhNormal`` policy that explores by sampling,
  ``SACLoss`` with automatic entropy tuning, the actor and the entropy coefficient updated every step.

A third family learns through the physics instead of from a replay buffer: SHAC (``algorithm="shac"``,
``shac`` and ``hyperl_shac``), whose deterministic actor is built here (:func:`build_actor`) and whose loss
and loop live in :mod:`hyperrl.shac`.

Each agent is one entry of :data:`AGENTS`. A new agent is a new entry (and, for Hydra, a yaml file
in ``conf/agent/``); :func:`build_agent` does the wiring for the TD3 and SAC ones.
"""

from __future__ import annotations

import copy
import math
from collections.abc import Iterator, Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import EnvBase
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SACLoss, SoftUpdate, TD3Loss, ValueEstimators
from torchrl.objectives.utils import distance_loss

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

__all__ = [
    "AgentConfig",
    "Agent",
    "Optimizers",
    "AGENTS",
    "ALGORITHMS",
    "agent_config",
    "build_agent",
    "build_actor",
    "env_dims",
    "SingleCriticActorTD3Loss",
    "ForeachSoftUpdate",
    "ClampedGaussianNoise",
]

ALGORITHMS = ("td3", "sac", "shac")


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
    # The family. "sac" ignores exploration_sigma, policy_noise and noise_clip (TD3's noise); its
    # agents set policy_delay=1, the actor and the entropy coefficient stepping with every critic step.
    algorithm: str = "td3"
    alpha_init: float = 1.0  # SAC: initial entropy coefficient (TorchRL's and Haarnoja et al.'s)
    alpha_lr: float = 3e-4  # SAC: Adam learning rate of log(alpha); the target entropy is -dim(action)
    # SHAC ("shac", hyperrl.shac): the actor learns through the system's differentiable transition.
    window: int = 16  # h: steps differentiated through per actor step (docs/results/cpu-quick/shac/gradient-health)
    rollout_envs: int = 64  # N: episodes rolled through the transition together
    lmbda: float = 0.95  # TD(lambda) of the value critic's targets
    value_arch: str = "mlp"  # the state-value critic: "mlp" or "hyper"
    critic_iterations: int = 16  # passes over a window's transitions per critic fit
    critic_minibatches: int = 4  # minibatches per pass
    grad_clip: float = 1.0  # the actor gradient's largest L2 norm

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
        """Reject a config no agent can be built from, or one that would train with a wrong sign or scale.

        Each message is one line naming the key (as ``agent.<key>`` on the command line), the value and
        the rule.

        Example:
            >>> try:
            ...     AgentConfig(exploration_sigma=-1.0).validate()
            ... except ValueError as err:
            ...     print(err)
            agent.exploration_sigma must be a finite number >= 0 (a noise scale), got -1.0
        """
        if self.algorithm not in ALGORITHMS:
            raise ValueError(f"agent.algorithm must be one of {list(ALGORITHMS)}, got {self.algorithm!r}")
        if self.value_arch not in ("mlp", "hyper"):
            raise ValueError(f"agent.value_arch must be 'mlp' or 'hyper', got {self.value_arch!r}")
        for name in ("window", "rollout_envs", "critic_iterations", "critic_minibatches"):
            if int(getattr(self, name)) < 1:
                raise ValueError(f"agent.{name} must be an integer >= 1, got {getattr(self, name)}")
        if not 0 <= self.lmbda <= 1:
            raise ValueError(f"agent.lmbda must be in [0, 1], got {self.lmbda}")
        if not (self.grad_clip > 0 and math.isfinite(self.grad_clip)):
            raise ValueError(f"agent.grad_clip must be a finite number > 0, got {self.grad_clip}")
        if self.arch not in ("mlp", "hyper"):
            raise ValueError(f"agent.arch must be 'mlp' or 'hyper', got {self.arch!r}")
        if self.loss_function not in ("l2", "smooth_l1", "l1"):
            raise ValueError(f"agent.loss_function must be 'l2', 'smooth_l1' or 'l1', got {self.loss_function!r}")
        if not self.hidden or any(int(w) < 1 for w in self.hidden):
            raise ValueError(f"agent.hidden widths must be integers >= 1, got {list(self.hidden)}")
        if self.arch == "hyper" and (not self.embedding or any(int(w) < 1 for w in self.embedding)):
            raise ValueError(f"agent.embedding widths must be integers >= 1, got {list(self.embedding)}")
        if self.arch == "hyper" and int(self.blocks_per_stage) < 1:
            raise ValueError(f"agent.blocks_per_stage must be >= 1, got {self.blocks_per_stage}")
        for name in ("actor_lr", "critic_lr", "alpha_init", "alpha_lr"):
            value = getattr(self, name)
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"agent.{name} must be a finite number > 0, got {value}")
        if not 0 < self.tau <= 1:
            raise ValueError(f"agent.tau must be in (0, 1] (the soft target update's weight), got {self.tau}")
        if not 0 <= self.gamma <= 1:
            raise ValueError(f"agent.gamma must be in [0, 1], got {self.gamma}")
        for name in ("exploration_sigma", "policy_noise", "noise_clip"):
            value = getattr(self, name)
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"agent.{name} must be a finite number >= 0 (a noise scale), got {value}")
        if int(self.policy_delay) < 1:
            raise ValueError(f"agent.policy_delay must be >= 1, got {self.policy_delay}")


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
    # SAC (Haarnoja et al. 2018): 2 x 256 MLPs, MSE, every learning rate 3e-4; HypeRL-SAC: hyperl's
    # networks, Huber loss and learning rates on SACLoss. Both step the actor with every critic step.
    "hyperl_sac": AgentConfig(
        algorithm="sac", arch="hyper", hidden=(256,), loss_function="smooth_l1", actor_lr=1e-4, policy_delay=1
    ),
    "sac": AgentConfig(algorithm="sac", policy_delay=1),
    # SHAC (Xu et al. 2022) through the differentiable transition: a deterministic tanh actor (td3's MLP, or
    # hyperl's hypernetwork actor of z = [observation, params]), a state-value critic fit to TD(lambda) targets.
    "shac": AgentConfig(algorithm="shac", actor_lr=1e-3, critic_lr=1e-3, tau=0.2, policy_delay=1),
    "hyperl_shac": AgentConfig(
        algorithm="shac", arch="hyper", hidden=(256,), actor_lr=1e-3, critic_lr=1e-3, tau=0.2, policy_delay=1
    ),
}


class _BoundNetwork:
    """A copy of one of a loss's networks whose parameter slots hold given tensors, called on plain tensors.

    TorchRL's losses keep a parameter-free copy of each network and swap a parameter set into it
    (``to_module``) around every call, with TensorDict plumbing on both sides. For the MLP baselines
    that costs more than a quarter of an update (``benchmarks/updates.py``). A bound copy is filled
    once with tensors that the optimisers and the target updater change in place, so it always
    computes with the current weights. Stacked critic parameters are an exception: a view of a
    parameter that is later updated in place back-propagates through ``as_strided`` (a copy of the
    whole stack per tensor), so the trained critics are re-filled with fresh ``unbind`` views at each
    call (:meth:`fill`), as TorchRL's own loop over critics does.
    """

    def __init__(self, network: TensorDictModule, params: TensorDictBase) -> None:
        self.network = copy.deepcopy(network)
        self._slots: list[tuple[dict, str]] = []
        flat = params.flatten_keys(".")
        for key in flat.keys():
            *path, attr = key.split(".")
            owner = self.network
            for name in path:
                owner = getattr(owner, name)
            self._slots.append((owner._parameters if attr in owner._parameters else owner._buffers, attr))
        self.fill(list(flat.values()))

    def fill(self, tensors: list[torch.Tensor]) -> None:
        for (table, attr), tensor in zip(self._slots, tensors, strict=True):
            table[attr] = tensor

    def __call__(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self.network.module(*inputs)


class SingleCriticActorTD3Loss(TD3Loss):
    """``TD3Loss`` with the same losses, bit for bit, computed without TorchRL's per-call overhead.

    - The actor loss evaluates only the first critic, as in Fujimoto et al. (2018). TorchRL's runs both
      critics and keeps ``Q1``; evaluating ``Q2`` there is pure overhead (the gradient is identical).
    - Where the actor and the critic are single-output :class:`~tensordict.nn.TensorDictModule` s and
      the critics are looped over (``deactivate_vmap=True``), both losses call networks bound to their
      parameter sets (:class:`_BoundNetwork`) on plain tensors: the same operations in the same order
      as ``TD3Loss.value_loss`` and ``actor_loss``, the same random draws, equal losses and gradients
      (``tests/test_td3_reproducible.py``), 1.3x the updates/s of the MLP baselines (``benchmarks/updates.py``).
      Other networks, and ``bind_networks = False``, take TorchRL's own path (the reference the tests
      and ``benchmarks/updates.py`` compare with).

    Example:
        >>> import torch
        >>> from hyperrl.agents import build_agent
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[16], seed=0)
        >>> agent = build_agent("td3", env, {"hidden": [32, 32]})
        >>> batch = env.rollout(2, break_when_any_done=False).reshape(-1)
        >>> critic_loss, _ = agent.loss.value_loss(batch)
        >>> actor_loss, _ = agent.loss.actor_loss(batch)
        >>> critic_loss.shape, actor_loss.requires_grad
        (torch.Size([]), True)
    """

    bind_networks: bool = True
    _bound: dict[str, Any] | None = None

    def _apply(self, fn, *args, **kwargs):
        self._bound = None  # .to(device) and friends make new tensors: bind again on the next call
        return super()._apply(fn, *args, **kwargs)

    def _bound_networks(self) -> dict[str, Any] | None:
        single_output = all(
            type(n) is TensorDictModule and len(n.out_keys) == 1 for n in (self.actor_network, self.qvalue_network)
        )
        if not (self.bind_networks and self.deactivate_vmap and single_output):
            return None
        if self._bound is None:
            critic, critic_params = self.qvalue_network, self.qvalue_network_params
            n = self.num_qvalue_nets
            self._bound = {
                "actor": _BoundNetwork(self.actor_network, self.actor_network_params),
                "target_actor": _BoundNetwork(self.actor_network, self.target_actor_network_params),
                "critics": [_BoundNetwork(critic, critic_params[k]) for k in range(n)],
                "stacked_critic_params": list(critic_params.flatten_keys(".").values()),
                "target_critics": [_BoundNetwork(critic, self.target_qvalue_network_params[k]) for k in range(n)],
                "frozen_critic": _BoundNetwork(critic, self._cached_detach_qvalue_network_params[0]),
            }
        return self._bound

    def value_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        nets = self._bound_networks()
        if nets is None:
            return super().value_loss(tensordict)
        keys = self.tensor_keys
        weights = self._maybe_get_priority_weight(tensordict)
        noise = (torch.randn_like(tensordict.get(keys.action)) * self.policy_noise).clamp(
            -self.noise_clip, self.noise_clip
        )
        next_td = tensordict.get("next")
        with torch.no_grad():
            next_inputs = {key: next_td.get(key) for key in self.actor_network.in_keys}
            next_action = (nets["target_actor"](*next_inputs.values()) + noise).clamp(self.min_action, self.max_action)
            next_inputs[keys.action] = next_action
            next_critic_inputs = [next_inputs[key] for key in self.qvalue_network.in_keys]
            next_q = torch.stack([q(*next_critic_inputs) for q in nets["target_critics"]]).squeeze(-1)
        next_target_qvalue = next_q.min(0)[0]
        critic_inputs = [tensordict.get(key) for key in self.qvalue_network.in_keys]
        views = [stacked.unbind(0) for stacked in nets["stacked_critic_params"]]
        current = []
        for k, q in enumerate(nets["critics"]):
            q.fill([v[k] for v in views])
            current.append(q(*critic_inputs))
        current_qvalue = torch.stack(current).squeeze(-1)
        estimate_td = tensordict.select(("next", keys.reward), ("next", keys.done), ("next", keys.terminated))
        estimate_td.set(("next", keys.state_action_value), next_target_qvalue.unsqueeze(-1))
        target_value = self.value_estimator.value_estimate(estimate_td).squeeze(-1)
        loss_qval = distance_loss(
            current_qvalue, target_value.expand_as(current_qvalue), loss_function=self.loss_function
        ).sum(0)
        metadata = {
            "td_error": (current_qvalue - target_value).pow(2),
            "next_state_value": next_target_qvalue.detach(),
            "pred_value": current_qvalue.detach(),
            "target_value": target_value.detach(),
        }
        return self._reduce_loss(loss_qval, tensordict=tensordict, weights=weights), metadata

    def actor_loss(self, tensordict: TensorDictBase) -> tuple[torch.Tensor, dict]:
        weights = self._maybe_get_priority_weight(tensordict)
        nets = self._bound_networks()
        if nets is None:
            td = tensordict.select(*self.actor_network.in_keys, strict=False)
            with self.actor_network_params.to_module(self.actor_network, preserve_module_state=False):
                td = self.actor_network(td)
            td = td.select(*self.qvalue_network.in_keys, strict=False)
            with self._cached_detach_qvalue_network_params[0].to_module(
                self.qvalue_network, preserve_module_state=False
            ):
                q1 = self.qvalue_network(td).get(self.tensor_keys.state_action_value).squeeze(-1)
        else:
            inputs = {key: tensordict.get(key) for key in self.actor_network.in_keys}
            inputs[self.tensor_keys.action] = nets["actor"](*inputs.values())
            q1 = nets["frozen_critic"](*[inputs[key] for key in self.qvalue_network.in_keys]).squeeze(-1)
        loss_actor = self._reduce_loss(-q1, tensordict=tensordict, weights=weights)
        return loss_actor, {"state_action_value_actor": q1.detach()}


class ClampedGaussianNoise(AdditiveGaussianModule):
    """``AdditiveGaussianModule`` whose projection onto the action bounds is a plain clamp, bounds cached.

    The same normal draw and the same values: ``Bounded.project`` clamps too, and clamping is exact. It
    skips the spec lookup and the ``is_in`` test that precede that clamp on every call, which at
    ``n_envs = 1`` cost more than the td3 actor itself (``benchmarks/collect.py``).

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.data import Bounded
        >>> noise = ClampedGaussianNoise(spec=Bounded(-1.0, 1.0, shape=(2,)), sigma_init=0.5, sigma_end=0.5)
        >>> out = noise(TensorDict(action=torch.full((4, 2), 0.9), batch_size=[4]))["action"]
        >>> bool(out.abs().max() <= 1.0)
        True
    """

    _bounds: tuple[torch.Tensor, torch.Tensor] | None = None

    def _apply(self, fn, *args, **kwargs):
        self._bounds = None
        return super()._apply(fn, *args, **kwargs)

    def _add_noise(self, action: torch.Tensor) -> torch.Tensor:
        if self._bounds is None or self._bounds[0].device != action.device:
            space = self.spec[self.action_key].space
            self._bounds = (space.low.to(action.device), space.high.to(action.device))
        noise = torch.normal(mean=self.mean.expand(action.shape), std=self.std.expand(action.shape))
        low, high = self._bounds
        return torch.clamp(action + noise.to(action.device) * self.sigma, low.expand_as(action), high.expand_as(action))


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
        """The twin critics' TD loss on ``batch`` (TD3: clipped double Q with target smoothing; SAC: soft double Q)."""
        if self.config.algorithm == "sac":
            return self.loss.qvalue_v2_loss(batch)[0]
        return self.loss.value_loss(batch)[0]

    def policy_losses(self, batch: TensorDictBase) -> dict[str, torch.Tensor]:
        """The losses of a policy step, keyed by the :class:`Optimizers` field that minimises each.

        TD3: ``actor``. SAC: ``actor`` and ``alpha``, the entropy coefficient's loss on the same
        sampled actions' log-probabilities (detached), as in ``SACLoss.forward``.
        """
        actor_loss, metadata = self.loss.actor_loss(batch)
        if self.config.algorithm != "sac":
            return {"actor": actor_loss}
        return {"actor": actor_loss, "alpha": self.loss.alpha_loss(metadata["log_prob"]).mean()}


def _net_kwargs(cfg: AgentConfig) -> dict[str, Any]:
    return dict(hidden=int(cfg.hidden[0]), embedding=tuple(cfg.embedding), blocks_per_stage=cfg.blocks_per_stage)


def _context(cfg: AgentConfig, obs_dim: int, params_dim: int) -> tuple[list[str], int]:
    """The keys an MLP reads and their total width."""
    keys = ["observation", "params"] if cfg.use_params else ["observation"]
    return keys, obs_dim + (params_dim if cfg.use_params else 0)


def build_actor(cfg: AgentConfig, obs_dim: int, params_dim: int, action_dim: int) -> TensorDictModule:
    """The deterministic actor of ``cfg``, freshly initialised: ``(observation[, params]) -> action``.

    SAC: a :class:`~hyperrl.nets.DeterministicPolicy` (``action = tanh(loc)``) around the ``TanhNormal``
    policy, which is its ``stochastic_actor`` and shares its parameters.

    Example:
        >>> from hyperrl.agents import AGENTS, build_actor
        >>> type(build_actor(AGENTS["sac"], 3, 4, 2)).__name__, build_actor(AGENTS["sac"], 3, 4, 2).in_keys
        ('DeterministicPolicy', ['observation', 'params'])
    """
    if cfg.arch == "hyper" and not cfg.use_params:
        raise ValueError("agent config: a hypernetwork agent needs params (use_params=true)")
    keys, in_dim = _context(cfg, obs_dim, params_dim)
    if cfg.algorithm == "sac":
        if cfg.arch == "hyper":
            gaussian = hyper_gaussian_actor(obs_dim, params_dim, action_dim, **_net_kwargs(cfg))
        else:
            gaussian = mlp_gaussian_actor(keys, in_dim, action_dim, cfg.hidden)
        return DeterministicPolicy(tanh_normal_actor(gaussian))
    if cfg.arch == "hyper":
        return hyper_actor(obs_dim, params_dim, action_dim, **_net_kwargs(cfg))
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


def agent_config(name: str, cfg: Mapping[str, Any] | AgentConfig | None = None) -> AgentConfig:
    """The checked config of agent ``name`` (a key of :data:`AGENTS`), ``cfg`` overriding its defaults.

    An unknown name or a config no agent can be built from is a one-line ``ValueError``.
    """
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {sorted(AGENTS)}")
    config = cfg if isinstance(cfg, AgentConfig) else AgentConfig.from_mapping(AGENTS[name], cfg)
    config.validate()
    return config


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
        raise ValueError(f"agent {name!r} learns through the physics: build it with hyperrl.shac.build_shac_agent")
    device = torch.device(device) if device is not None else env.device
    dims = env_dims(env)
    actor, critics = build_actor(config, *dims), _make_critics(config, *dims)
    actor, critics = actor.to(device), [c.to(device) for c in critics]
    for network in (actor, *critics):  # before the loss copies them
        set_precision(network, precision)
    action_spec = env.action_spec_unbatched.to(device)

    # Two critic modules (not one) so that the loss keeps each critic's own initialisation instead of
    # re-drawing both uniformly between the min and max of the first (which ruins the hypernet init).
    if config.algorithm == "sac":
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
    else:
        exploration = TensorDictSequential(
            actor,
            ClampedGaussianNoise(
                spec=action_spec,
                sigma_init=float(config.exploration_sigma),
                sigma_end=float(config.exploration_sigma),
                annealing_num_steps=1,
                device=device,
            ),
        )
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
    target_updater = ForeachSoftUpdate(loss, tau=float(config.tau))
    return Agent(name, config, actor, exploration, critics, loss, target_updater)

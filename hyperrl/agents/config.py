"""What distinguishes one agent from another: :class:`AgentConfig` and the registry :data:`AGENTS` of named agents.

Four families share the config: TD3 (:mod:`hyperrl.agents.td3`), SAC (:mod:`hyperrl.agents.sac`), SHAC
(:mod:`hyperrl.agents.shac`) and DAgger (:mod:`hyperrl.agents.dagger`), picked by ``algorithm``. A new agent is an
entry of :data:`AGENTS` (and, for Hydra, a yaml file in ``conf/agent/``).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from typing import Any

__all__ = ["ALGORITHMS", "AGENTS", "AgentConfig", "agent_config"]

ALGORITHMS = ("td3", "sac", "shac", "dagger")
TD3_SAC_TAU = 0.005  # AgentConfig.tau's default; a shac agent (target_keep instead) leaves it there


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
    tau: float = TD3_SAC_TAU  # TD3, SAC: target <- (1 - tau) * target + tau * online (TorchRL's SoftUpdate)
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
    # SHAC ("shac", hyperrl.agents.shac): the actor learns through the system's differentiable transition.
    # h: steps differentiated through per actor step; None: the system's own, ParametricEnv.shac_window (KS 128,
    # the gyre 16), which the SHAC agents take. The trainer records the number it resolves to. Other families
    # ignore the key; its 16 is what their runs have always recorded, so that they stay the same runs.
    window: int | None = 16
    rollout_envs: int = 64  # N: episodes rolled through the transition together
    lmbda: float = 0.95  # TD(lambda) of the value critic's targets
    value_arch: str = "mlp"  # the state-value critic: "mlp" or "hyper"
    critic_iterations: int = 16  # passes over a window's transitions per critic fit
    critic_minibatches: int = 4  # minibatches per pass
    grad_clip: float = 1.0  # the actor gradient's largest L2 norm
    # The share of the old target value net kept at each update, SHAC's target_critic_alpha:
    # target <- target_keep * target + (1 - target_keep) * critic. TD3 and SAC follow `tau` instead.
    target_keep: float = 0.2
    # SHAC's own actor (Xu et al. 2022): a TanhNormal policy whose windows sample by reparameterisation, so the
    # return's gradient reaches its scale too; actor.pt acts by tanh(loc). False: a deterministic tanh actor.
    stochastic_actor: bool = False
    # DAgger ("dagger", hyperrl.agents.dagger): the actor regressed on the MPC's actions at the states it visits.
    beta_decay: float = 0.5  # iteration i acts with the teacher at rate beta_decay^(i-1): the first is all teacher
    teacher_horizon: int | None = None  # None: the system's MPC horizon (hyperrl.control.default_mpc)
    teacher_iterations: int | None = None  # None: the system's MPC iterations
    # None: the system's MPC replan_every, so a label is the action the MPC itself takes at that step (between its
    # plans it follows the last one); 1: a fresh plan at every labelled state, replan_every times the planner's cost.
    teacher_replan_every: int | None = None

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
        if not 0 <= self.beta_decay <= 1:
            raise ValueError(f"agent.beta_decay must be in [0, 1], got {self.beta_decay}")
        for name in ("teacher_horizon", "teacher_iterations", "teacher_replan_every"):
            if getattr(self, name) is not None and int(getattr(self, name)) < 1:
                raise ValueError(f"agent.{name} must be an integer >= 1 or null, got {getattr(self, name)}")
        if self.value_arch not in ("mlp", "hyper"):
            raise ValueError(f"agent.value_arch must be 'mlp' or 'hyper', got {self.value_arch!r}")
        for name in ("window", "rollout_envs", "critic_iterations", "critic_minibatches"):
            if name == "window" and self.window is None:
                continue  # the system's window, resolved where the agent meets its env
            if int(getattr(self, name)) < 1:
                raise ValueError(f"agent.{name} must be an integer >= 1, got {getattr(self, name)}")
        if not 0 <= (keep := self.target_keep) < 1:
            raise ValueError(f"agent.target_keep must be in [0, 1) (the share of the old target kept), got {keep}")
        if self.algorithm == "shac" and self.tau != TD3_SAC_TAU:
            raise ValueError(
                "agent.tau is the TD3 and SAC target rate; a shac agent's target net keeps agent.target_keep of "
                f"itself at each update (SHAC's target_critic_alpha): set that instead, got agent.tau={self.tau}"
            )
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
        if self.stochastic_actor and self.algorithm != "shac":
            raise ValueError(
                f"agent.stochastic_actor is SHAC's option; a {self.algorithm} agent's actor is fixed by its family"
            )


AGENTS: dict[str, AgentConfig] = {
    # Reference-code learning rates are 5e-5 (critic) and 1e-6 (actor) at the paper's widths; see README.
    "hyperl": AgentConfig(arch="hyper", hidden=(256,), loss_function="smooth_l1", actor_lr=1e-4, critic_lr=3e-4),
    "td3": AgentConfig(),
    "td3_huber": AgentConfig(loss_function="smooth_l1"),
    "td3_2layers": AgentConfig(hidden=(256,)),
    "td3_nomu": AgentConfig(use_params=False),
    # hyperl's networks on the observation alone: what the hypernetwork gives without mu (the ablation of td3_nomu).
    "hyperl_nomu": AgentConfig(
        arch="hyper", use_params=False, hidden=(256,), loss_function="smooth_l1", actor_lr=1e-4, critic_lr=3e-4
    ),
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
    # window=None: each system's own (ParametricEnv.shac_window); target_keep: SHAC's 0.2 (the default).
    "shac": AgentConfig(algorithm="shac", actor_lr=1e-3, critic_lr=1e-3, policy_delay=1, window=None),
    "hyperl_shac": AgentConfig(
        algorithm="shac", arch="hyper", hidden=(256,), actor_lr=1e-3, critic_lr=1e-3, policy_delay=1, window=None
    ),
    # DAgger (Ross et al. 2011) of the system's MPC: td3's tanh MLP actor, or hyperl's hypernetwork actor of z,
    # regressed (MSE in action space, Adam) on the teacher's actions at the states the mixture policy visits.
    "dagger": AgentConfig(algorithm="dagger", actor_lr=1e-3),
    "hyperl_dagger": AgentConfig(algorithm="dagger", arch="hyper", hidden=(256,), actor_lr=1e-3),
}


def agent_config(name: str, cfg: Mapping[str, Any] | AgentConfig | None = None) -> AgentConfig:
    """The checked config of agent ``name`` (a key of :data:`AGENTS`), ``cfg`` overriding its defaults.

    An unknown name or a config no agent can be built from is a one-line ``ValueError``.
    """
    if name not in AGENTS:
        raise ValueError(f"unknown agent {name!r}; choose one of {sorted(AGENTS)}")
    config = cfg if isinstance(cfg, AgentConfig) else AgentConfig.from_mapping(AGENTS[name], cfg)
    config.validate()
    return config

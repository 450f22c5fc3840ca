"""SHAC: a policy learned through the system's differentiable transition (Xu et al., ICLR 2022).

The actor is rolled ``h`` steps (a *window*) through :meth:`~hyperrl.envs.ParametricEnv.transition` from ``N``
episode states at once, and follows the gradient of

    L_actor = -1/(N h) sum_i [ sum_{t < T_i} gamma^t r_t + gamma^{T_i} V'(s_{T_i}) ],

where ``T_i`` is the step at which row ``i``'s episode ends inside the window (``h`` when it does not), the
bootstrap ``V'`` (the target value net) is cut where the episode terminates, and the gradient reaches the
actor's parameters through every action, state and reward of the window. A state-value critic ``V`` is then
fit to the TD(lambda) targets of the detached window (TorchRL's :class:`~torchrl.objectives.value.TDLambdaEstimator`
with the target net), and the target net follows it by :class:`~torchrl.objectives.SoftUpdate`, keeping
``target_keep`` of itself at each update (SHAC's ``target_critic_alpha``, 0.2: a fast target).
The window ``h`` is the system's own (:attr:`~hyperrl.envs.ParametricEnv.shac_window`) unless ``window`` says.

Two choices of our own (``docs/physics.md`` says why):

- **A deterministic actor** (the TD3 agents' ``tanh`` actor), not SHAC's reparameterised Gaussian. The systems are
  deterministic and every episode starts from a random state and a random mu, so the rollouts explore the
  state space without action noise; the gradient then carries no sampling variance, and the policy that is
  trained is the one that is evaluated, saved to ``actor.pt`` and planned against.
- **A row whose episode ends inside the window stops there** (its later steps are masked out of both losses)
  and is reset at the window's end, instead of SHAC's reset in the middle of the window. One vectorised
  rollout serves rows that are at different steps of their episodes; at most ``h - 1`` simulated steps per
  episode are wasted, and they are not counted as frames.

Example:
    >>> import torch
    >>> from hyperrl.envs import GyreEnv
    >>> from hyperrl.agents.shac import WindowStart, build_shac_agent, rollout_window
    >>> env = GyreEnv(batch_size=[8], seed=0)
    >>> agent = build_shac_agent("shac", env, {"hidden": [16, 16], "window": 4})
    >>> td = env.reset()
    >>> start = WindowStart(env.state, torch.zeros(8, dtype=torch.long), td["params"])
    >>> window = rollout_window(env, agent.actor, start, 4)
    >>> window.batch_size, window["next", "reward"].requires_grad
    (torch.Size([8, 4]), True)
    >>> losses = agent.loss(window)
    >>> sorted(losses.keys())
    ['loss_actor', 'loss_value']
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping
from dataclasses import dataclass, replace
from typing import Any, NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule, SoftUpdate, ValueEstimators
from torchrl.objectives.value import TDLambdaEstimator

from hyperrl.agents.base import build_actor, env_dims
from hyperrl.agents.config import AgentConfig, agent_config
from hyperrl.envs import ParametricEnv
from hyperrl.nets import hyper_value, mlp_value
from hyperrl.nets.precision import set_precision

__all__ = [
    "SHACLoss",
    "ShacAgent",
    "WindowStart",
    "build_shac_agent",
    "check_differentiable",
    "rollout_window",
    "target_updater",
    "with_system_window",
]


def check_differentiable(env: ParametricEnv, system: str) -> None:
    """Raise ``ValueError`` (one line) unless ``env`` has the pure transition and observation SHAC steps through."""
    if not (type(env).has_transition() and type(env).has_observe()):
        raise ValueError(f"{system} has no differentiable transition; shac needs one")


def with_system_window(config: AgentConfig, system: type[ParametricEnv]) -> AgentConfig:
    """``config`` with ``window=None`` replaced by the system's own window, ``system.shac_window``.

    Example:
        >>> from hyperrl.agents import AGENTS
        >>> from hyperrl.envs import GyreEnv, KSEnv
        >>> with_system_window(AGENTS["shac"], KSEnv).window, with_system_window(AGENTS["shac"], GyreEnv).window
        (128, 16)
    """
    return config if config.window is not None else replace(config, window=int(system.shac_window))


def target_updater(loss: SHACLoss, target_keep: float) -> SoftUpdate:
    """TorchRL's :class:`~torchrl.objectives.SoftUpdate` that keeps ``target_keep`` of the target at each step.

    ``target <- target_keep * target + (1 - target_keep) * value``: SHAC's ``target_critic_alpha``, which is
    TorchRL's ``eps`` (``tau = 1 - eps``).

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> agent = build_shac_agent("shac", GyreEnv(batch_size=[2], seed=0), {"hidden": [8, 8]})
        >>> agent.target_updater.eps, target_updater(agent.loss, 0.5).eps  # SHAC's default, then another
        (0.2, 0.5)
    """
    with warnings.catch_warnings():  # TorchRL warns below eps 0.5, a rate unusual for DQN-style targets: SHAC's is 0.2
        warnings.filterwarnings("ignore", message="Found an eps value < 0.5", category=UserWarning)
        return SoftUpdate(loss, eps=float(target_keep))


class WindowStart(NamedTuple):
    """Where the ``N`` rows of a window start: states ``(N, state_dim)``, steps ``(N,)``, mu ``(N, params_dim)``."""

    state: torch.Tensor
    step_count: torch.Tensor
    params: torch.Tensor


def rollout_window(env: ParametricEnv, actor: TensorDictModule, start: WindowStart, horizon: int) -> TensorDictBase:
    """``horizon`` steps of ``actor`` through ``env.transition`` from ``start``, differentiable end to end.

    Returns a TensorDict of batch ``(N, horizon)`` in TorchRL's rollout layout: ``observation``, ``params``,
    ``action``, ``alive`` (the step belongs to the row's episode: no earlier step of the window ended it), and
    ``next`` with ``observation``, ``params``, ``reward``, ``state_cost``, ``action_cost``, ``done``,
    ``terminated``, ``truncated`` and ``state`` (the state after the step). Rewards, observations and states
    keep their autograd graph. A step ends the episode when the system terminates, at ``max_steps``, or when
    the next state is not finite (KS's divergence, truncated there as the env's step does); the rows after it
    are frozen at that state (detached) until the window ends.
    """
    state, step, params = start
    alive = torch.ones(state.shape[0], dtype=torch.bool, device=state.device)
    steps = []
    for _ in range(horizon):  # a loop over time: each step needs the last one's state
        observation = env.observe(state, step, params)
        action = actor(TensorDict(observation=observation, params=params, batch_size=state.shape[:1]))["action"]
        out = env.transition(state, step, action, params)
        finite = torch.isfinite(out.next_state).all(dim=-1)
        next_state = torch.where(finite[:, None], out.next_state, state.detach())
        step = step + 1
        terminated = out.terminated & finite
        truncated = ((step >= env.max_steps) | ~finite) & ~terminated
        done = terminated | truncated
        steps.append(
            {
                "observation": observation,
                "params": params,
                "action": action,
                "alive": alive,
                ("next", "observation"): env.observe(next_state, step, params),
                ("next", "params"): params,
                ("next", "reward"): out.reward[:, None],
                ("next", "state_cost"): out.state_cost[:, None],
                ("next", "action_cost"): out.action_cost[:, None],
                ("next", "done"): done[:, None],
                ("next", "terminated"): terminated[:, None],
                ("next", "truncated"): truncated[:, None],
                ("next", "state"): next_state,
            }
        )
        alive = alive & ~done
        state = torch.where(alive[:, None], next_state, next_state.detach())
    return TensorDict.stack([TensorDict(s, batch_size=state.shape[:1]) for s in steps], dim=1)


class SHACLoss(LossModule):
    """SHAC's two losses on a window from :func:`rollout_window`, in the style of TorchRL's losses.

    - :meth:`actor_loss`: ``-mean_i [sum_t gamma^t r_t + gamma^T V'(s_T)] / h`` over the rows, the rewards
      of each row's own episode only, the bootstrap by the target value net where the episode goes on (the
      window's end, or a truncation) and none where it terminated. Differentiable through the physics.
    - :meth:`value_targets`: TD(lambda) targets of the detached window (``value_target``), with the target net.
    - :meth:`value_loss`: the critic's mean squared error to those targets on a (mini)batch of transitions.

    ``forward`` computes both losses of one window (the targets from the same window), as TorchRL's losses do.
    """

    default_value_estimator = ValueEstimators.TDLambda
    actor_network: TensorDictModule
    value_network: TensorDictModule
    actor_network_params: TensorDictParams
    value_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams
    target_value_network_params: TensorDictParams

    def __init__(
        self,
        actor_network: TensorDictModule,
        value_network: TensorDictModule,
        *,
        gamma: float = 0.99,
        lmbda: float = 0.95,
    ) -> None:
        super().__init__()
        self.convert_to_functional(actor_network, "actor_network")
        self.convert_to_functional(value_network, "value_network", create_target_params=True)
        self.gamma, self.lmbda = float(gamma), float(lmbda)
        self.make_value_estimator()

    def make_value_estimator(self, value_type: ValueEstimators | None = None, **hyperparams: Any) -> None:
        """TD(lambda) of the value net (SHAC's critic targets); ``gamma`` and ``lmbda`` default to the loss's."""
        if value_type not in (None, ValueEstimators.TDLambda):
            raise NotImplementedError(f"{type(self).__name__} fits its critic to TD(lambda) targets, not {value_type}")
        self._value_estimator = TDLambdaEstimator(
            gamma=hyperparams.get("gamma", self.gamma),
            lmbda=hyperparams.get("lmbda", self.lmbda),
            value_network=self.value_network,
        )

    def _target_values(self, observations: TensorDictBase) -> torch.Tensor:
        with self.target_value_network_params.to_module(self.value_network):
            return self.value_network(observations.select(*self.value_network.in_keys))["state_value"].squeeze(-1)

    def actor_loss(self, window: TensorDictBase) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
        nxt = window["next"]
        alive = window["alive"].to(nxt["reward"].dtype)
        horizon = window.shape[1]
        discount = self.gamma ** torch.arange(horizon, dtype=alive.dtype, device=alive.device)
        rewards = (discount * alive * nxt["reward"].squeeze(-1)).sum(-1)
        ends = nxt["done"].squeeze(-1).clone()
        ends[:, -1] = True  # every row's window ends somewhere: where its episode did, or at the last step
        bootstrap = alive * ends * ~nxt["terminated"].squeeze(-1)
        values = self._target_values(nxt)
        returns = rewards + (bootstrap * self.gamma * discount * values).sum(-1)
        return -returns.mean() / horizon, {"window_return": returns.detach()}

    @torch.no_grad()
    def value_targets(self, window: TensorDictBase) -> TensorDictBase:
        """The detached window with ``value_target`` (TD(lambda), target net), and its alive transitions only."""
        data = window.detach().select(*self.value_network.in_keys, "alive", "next")
        data = self.value_estimator(
            data, params=self.value_network_params.detach(), target_params=self.target_value_network_params
        )
        return data[data["alive"]]

    def value_loss(self, batch: TensorDictBase) -> torch.Tensor:
        with self.value_network_params.to_module(self.value_network):
            value = self.value_network(batch.select(*self.value_network.in_keys))["state_value"]
        return (value - batch["value_target"]).pow(2).mean()

    def forward(self, window: TensorDictBase) -> TensorDictBase:
        loss_actor, _ = self.actor_loss(window)
        loss_value = self.value_loss(self.value_targets(window))
        return TensorDict(loss_actor=loss_actor, loss_value=loss_value)


@dataclass
class ShacAgent:
    """A SHAC agent: the deterministic ``actor`` (saved to ``actor.pt``), its value critic, loss and target updater."""

    name: str
    config: AgentConfig
    actor: TensorDictModule
    value: TensorDictModule
    loss: SHACLoss
    target_updater: SoftUpdate

    @property
    def window_actor(self) -> TensorDictModule:
        """What acts in the training windows: the ``TanhNormal`` policy under ``stochastic_actor`` (sampling by
        reparameterisation under :data:`~torchrl.envs.ExplorationType.RANDOM`), else ``actor`` itself."""
        return self.actor.stochastic_actor if self.config.stochastic_actor else self.actor

    def optimizers(self) -> tuple[torch.optim.Optimizer, torch.optim.Optimizer]:
        """Adam for the actor and for the value critic, in the order checkpoints store them."""
        actor_params = list(self.loss.actor_network_params.flatten_keys().values())
        value_params = list(self.loss.value_network_params.flatten_keys().values())
        return (
            torch.optim.Adam(actor_params, lr=self.config.actor_lr),
            torch.optim.Adam(value_params, lr=self.config.critic_lr),
        )


def build_shac_agent(
    name: str,
    env: ParametricEnv,
    cfg: Mapping[str, Any] | AgentConfig | None = None,
    device: torch.device | str | None = None,
    precision: str = "fp32",
) -> ShacAgent:
    """Build SHAC agent ``name`` (``shac`` or ``hyperl_shac``, or any :data:`~hyperrl.agents.AGENTS` entry of
    ``algorithm="shac"``) for ``env``, with ``cfg`` overriding its defaults.

    ``value_arch`` chooses the critic: ``"mlp"`` (``hidden`` widths over ``[observation, params]``) or
    ``"hyper"`` (hyperl's hypernetwork of ``z`` generating a two-layer main net of ``z``). ``window=None`` (the
    SHAC agents' default) is the env's own, :attr:`~hyperrl.envs.ParametricEnv.shac_window`.
    """
    config = with_system_window(agent_config(name, cfg), type(env))
    if config.algorithm != "shac":
        raise ValueError(f"agent {name!r} is a {config.algorithm} agent: build it with hyperrl.agents.build_agent")
    device = torch.device(device) if device is not None else env.device
    obs_dim, params_dim, action_dim = env_dims(env)
    actor = build_actor(config, obs_dim, params_dim, action_dim)
    if config.value_arch == "hyper":
        value = hyper_value(
            obs_dim, params_dim, hidden=int(config.hidden[0]), embedding=tuple(config.embedding),
            blocks_per_stage=config.blocks_per_stage,
        )  # fmt: skip
    else:
        value = mlp_value(["observation", "params"], obs_dim + params_dim, config.hidden)
    actor, value = actor.to(device), value.to(device)
    for network in (actor, value):
        set_precision(network, precision)
    loss = SHACLoss(actor, value, gamma=config.gamma, lmbda=config.lmbda)
    # The loss holds the value net's parameters; point the module at them so that `agent.value` is the trained one.
    loss.value_network_params.detach().to_module(value)
    return ShacAgent(name, config, actor, value, loss, target_updater(loss, config.target_keep))

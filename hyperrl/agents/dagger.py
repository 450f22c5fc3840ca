"""DAgger: a policy learned by imitation of a teacher at the states it visits (Ross, Gordon and Bagnell, AISTATS 2011).

Iteration ``i`` rolls out the mixture policy ``pi_i = beta_i teacher + (1 - beta_i) learner`` (a coin per row and
step: with probability ``beta_i`` the row takes the teacher's action), labels every visited state with the
teacher's action there, adds the labelled states to the aggregated data set, and fits the learner to all of it
by regression. The schedule is Ross et al.'s exponential one, ``beta_i = beta_decay^(i-1)``: the first iteration
is the teacher's alone, and ``beta_decay = 0`` is their ``beta_i = 1[i = 1]``.

The teacher is the library's MPC (:mod:`hyperrl.control`), planned through the system's transition: the
training loop that queries it lives above the agents (:mod:`hyperrl.training.imitation_loop`). What is here is
what is the agent's own: the schedule (:func:`mixture_weight`), the mixing (:func:`mix`), the regression loss
(:class:`ImitationLoss`, in action space) and its gradient step (:meth:`DaggerAgent.update`). The actor is the
TD3 agents' deterministic ``tanh`` actor (td3's MLP, or hyperl's hypernetwork of ``z = [observation, params]``),
so ``actor.pt`` loads, evaluates and plans against as every other agent's does.

Example:
    >>> import torch
    >>> from tensordict import TensorDict
    >>> from hyperrl.envs import GyreEnv
    >>> from hyperrl.agents.dagger import build_dagger_agent
    >>> env = GyreEnv(batch_size=[4], seed=0)
    >>> agent = build_dagger_agent("dagger", env, {"hidden": [16, 16]})
    >>> batch = TensorDict(observation=torch.rand(8, 3), params=torch.rand(8, 4),
    ...                    teacher_action=torch.zeros(8, 2), batch_size=[8])
    >>> (optimizer,) = agent.optimizers()
    >>> loss = agent.update(optimizer, batch)
    >>> loss.shape, bool(loss > 0)
    (torch.Size([]), True)
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase, TensorDictParams
from tensordict.nn import TensorDictModule
from torchrl.objectives import LossModule
from torchrl.objectives.utils import distance_loss

from hyperrl.agents.base import build_actor, env_dims
from hyperrl.agents.config import AgentConfig, agent_config
from hyperrl.envs import ParametricEnv
from hyperrl.nets.precision import set_precision

__all__ = ["TEACHER_ACTION", "DaggerAgent", "ImitationLoss", "build_dagger_agent", "check_plannable", "mix",
           "mixture_weight"]  # fmt: skip

TEACHER_ACTION = "teacher_action"  # the label of a stored state: the teacher's action there


def check_plannable(env: ParametricEnv, system: str) -> None:
    """Raise ``ValueError`` (one line) unless ``env`` has the pure transition the teacher plans through."""
    if not type(env).has_transition():
        raise ValueError(f"{system} has no transition; dagger needs one")


def mixture_weight(beta_decay: float, iteration: int) -> float:
    """``beta_i = beta_decay^(i-1)``: the teacher's share of the actions of iteration ``i`` (1-based).

    Example:
        >>> [mixture_weight(0.5, i) for i in (1, 2, 3)], [mixture_weight(0.0, i) for i in (1, 2)]
        ([1.0, 0.5, 0.25], [1.0, 0.0])
    """
    return float(beta_decay) ** (iteration - 1)  # 0.0 ** 0 == 1.0: the first iteration is the teacher's


def mix(teacher: torch.Tensor, learner: torch.Tensor, beta: float, generator: torch.Generator) -> torch.Tensor:
    """The mixture's actions ``(B, d)``: each row the teacher's with probability ``beta``, else the learner's.

    One coin per row from ``generator``, drawn whatever ``beta`` is, so that the run's random stream does not
    depend on the schedule.

    Example:
        >>> import torch
        >>> g = torch.Generator().manual_seed(0)
        >>> mix(torch.ones(3, 2), torch.zeros(3, 2), 1.0, g).tolist()
        [[1.0, 1.0], [1.0, 1.0], [1.0, 1.0]]
    """
    coin = torch.rand(teacher.shape[0], generator=generator, device=teacher.device) < beta
    return torch.where(coin[:, None], teacher, learner)


class ImitationLoss(LossModule):
    """The regression of the actor's action on the teacher's, in action space, in the style of TorchRL's losses.

    ``forward`` takes a batch of ``observation``, ``params`` and :data:`TEACHER_ACTION` and returns
    ``loss_actor``: the mean ``loss_function`` distance (``"l2"``: the squared error, DAgger's MSE) between the
    actor's action and the label, over the batch and the action's coordinates.
    """

    actor_network: TensorDictModule
    actor_network_params: TensorDictParams
    target_actor_network_params: TensorDictParams

    def __init__(self, actor_network: TensorDictModule, *, loss_function: str = "l2") -> None:
        super().__init__()
        self.convert_to_functional(actor_network, "actor_network")  # shares the actor's parameters
        self.loss_function = loss_function

    def forward(self, tensordict: TensorDictBase) -> TensorDictBase:
        inputs = tensordict.select(*self.actor_network.in_keys)
        with self.actor_network_params.to_module(self.actor_network):
            action = self.actor_network(inputs)["action"]
        loss = distance_loss(action, tensordict[TEACHER_ACTION], loss_function=self.loss_function)
        return TensorDict(loss_actor=loss.mean())


@dataclass
class DaggerAgent:
    """A DAgger agent: the deterministic ``actor`` (saved to ``actor.pt``) and its regression loss."""

    name: str
    config: AgentConfig
    actor: TensorDictModule
    loss: ImitationLoss

    def optimizers(self) -> tuple[torch.optim.Optimizer]:
        """Adam for the actor (and its hypernetwork), at ``actor_lr``: the one optimiser checkpoints store."""
        params = list(self.loss.actor_network_params.flatten_keys().values())
        return (torch.optim.Adam(params, lr=self.config.actor_lr),)

    def update(self, optimizer: torch.optim.Optimizer, batch: TensorDictBase) -> torch.Tensor:
        """One gradient step of the regression on ``batch``; returns the detached loss before the step."""
        loss = self.loss(batch)["loss_actor"]
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        optimizer.step()
        return loss.detach()


def build_dagger_agent(
    name: str,
    env: ParametricEnv,
    cfg: Mapping[str, Any] | AgentConfig | None = None,
    device: torch.device | str | None = None,
    precision: str = "fp32",
) -> DaggerAgent:
    """Build DAgger agent ``name`` (``dagger``, ``hyperl_dagger``, or any :data:`~hyperrl.agents.AGENTS` entry of
    ``algorithm="dagger"``) for ``env``, with ``cfg`` overriding its defaults.

    The actor is :func:`~hyperrl.agents.base.build_actor`'s, as :func:`~hyperrl.agents.policy.load_policy` rebuilds it.
    """
    config = agent_config(name, cfg)
    if config.algorithm != "dagger":
        raise ValueError(f"agent {name!r} is a {config.algorithm} agent, not a dagger one")
    device = torch.device(device) if device is not None else env.device
    actor = build_actor(config, *env_dims(env)).to(device)
    set_precision(actor, precision)
    return DaggerAgent(name, config, actor, ImitationLoss(actor, loss_function=config.loss_function))

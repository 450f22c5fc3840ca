"""TD3 (Fujimoto et al. 2018): the loss, the exploration noise and the update of HypeRL-TD3 and the TD3 baselines.

A deterministic actor explored with clipped Gaussian noise, twin critics trained on clipped double-Q targets with
target policy smoothing, the actor and the targets updated every ``policy_delay``-th critic step (:func:`update`).
"""

from __future__ import annotations

import copy
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.data import Bounded
from torchrl.modules import AdditiveGaussianModule
from torchrl.objectives import SoftUpdate, TD3Loss
from torchrl.objectives.utils import distance_loss

from hyperrl.agents.config import AgentConfig
from hyperrl.agents.optimizers import Optimizers

__all__ = ["ClampedGaussianNoise", "SingleCriticActorTD3Loss", "make_loss", "critic_loss", "policy_losses", "update"]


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


def make_loss(
    actor: TensorDictModule, critics: list[TensorDictModule], config: AgentConfig, action_spec: Bounded, device
) -> tuple[TensorDictSequential, SingleCriticActorTD3Loss]:
    """The exploration policy (the actor plus clipped Gaussian noise) and the TD3 loss of two critic modules."""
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
    return exploration, loss


def critic_loss(loss_module: TD3Loss, batch: TensorDictBase) -> torch.Tensor:
    """The twin critics' TD loss: clipped double Q, with target policy smoothing."""
    return loss_module.value_loss(batch)[0]


def policy_losses(loss_module: TD3Loss, batch: TensorDictBase) -> dict[str, torch.Tensor]:
    """``actor``: minus the first critic's value of the actor's action."""
    return {"actor": loss_module.actor_loss(batch)[0]}


def update(
    loss_module: TD3Loss, target_updater: SoftUpdate, optimizers: Optimizers, batch: TensorDictBase, update_actor: bool
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """One critic step and, if ``update_actor`` (every ``policy_delay``-th call), one actor step and the targets'.

    The actor's loss is computed after the critic step, as in Fujimoto et al.'s TD3. Returns the detached critic
    and actor losses (``None`` without an actor step).
    """
    loss = critic_loss(loss_module, batch)
    step(optimizers.critic, loss)
    if not update_actor:
        return loss.detach(), None
    actor_loss = policy_losses(loss_module, batch)["actor"]
    step(optimizers.actor, actor_loss)
    target_updater.step()
    return loss.detach(), actor_loss.detach()


def step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    """One gradient step of ``optimizer`` on ``loss``."""
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()

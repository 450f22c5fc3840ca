"""Policy and value networks as ``TensorDictModule``s reading ``observation`` and ``params``.

TD3 and SHAC agents act with a deterministic actor (``-> action``); SAC agents with a ``TanhNormal`` policy
over a Gaussian head (``-> loc, scale -> action``, :mod:`hyperrl.nets.stochastic`). TD3 and SAC critics are
action values (``-> state_action_value``); SHAC's is a state value (``-> state_value``).
"""

from __future__ import annotations

from collections.abc import Sequence

from tensordict.nn import TensorDictModule

from hyperrl.nets.hyper import (
    HyperActor,
    HyperCritic,
    HyperEmbedding,
    HyperGaussianActor,
    HyperMainNet,
    HyperValue,
    ResBlock,
)
from hyperrl.nets.mlp import MLPActor, MLPCritic, MLPGaussianActor
from hyperrl.nets.stochastic import DeterministicPolicy, tanh_normal_actor

__all__ = [
    "ResBlock",
    "HyperEmbedding",
    "HyperMainNet",
    "HyperActor",
    "HyperGaussianActor",
    "HyperCritic",
    "HyperValue",
    "MLPActor",
    "MLPGaussianActor",
    "MLPCritic",
    "DeterministicPolicy",
    "hyper_actor",
    "hyper_gaussian_actor",
    "hyper_critic",
    "hyper_value",
    "mlp_actor",
    "mlp_gaussian_actor",
    "mlp_critic",
    "mlp_value",
    "tanh_normal_actor",
]

CONTEXT_KEYS = ("observation", "params")


def _context_keys(params_dim: int) -> list[str]:
    # A hypernetwork agent without mu (params_dim 0) reads the observation alone: z is the observation.
    return list(CONTEXT_KEYS) if params_dim else ["observation"]


def hyper_actor(obs_dim: int, params_dim: int, action_dim: int, **kwargs) -> TensorDictModule:
    """``TensorDictModule(HyperActor)``: ``(observation, params) -> action``, ``observation -> action`` without mu."""
    net = HyperActor(obs_dim, params_dim, action_dim, **kwargs)
    return TensorDictModule(net, in_keys=_context_keys(params_dim), out_keys=["action"])


def hyper_gaussian_actor(obs_dim: int, params_dim: int, action_dim: int, **kwargs) -> TensorDictModule:
    """``TensorDictModule(HyperGaussianActor)``: ``(observation, params) -> (loc, scale)``."""
    net = HyperGaussianActor(obs_dim, params_dim, action_dim, **kwargs)
    return TensorDictModule(net, in_keys=_context_keys(params_dim), out_keys=["loc", "scale"])


def hyper_critic(obs_dim: int, params_dim: int, action_dim: int, **kwargs) -> TensorDictModule:
    """``TensorDictModule(HyperCritic)``: ``(observation, params, action) -> state_action_value``."""
    net = HyperCritic(obs_dim, params_dim, action_dim, **kwargs)
    return TensorDictModule(net, in_keys=[*_context_keys(params_dim), "action"], out_keys=["state_action_value"])


def mlp_actor(in_keys: Sequence[str], in_dim: int, action_dim: int, hidden: Sequence[int]) -> TensorDictModule:
    """``TensorDictModule(MLPActor)`` reading ``in_keys`` (``["observation", "params"]`` or ``["observation"]``)."""
    return TensorDictModule(MLPActor(in_dim, action_dim, hidden), in_keys=list(in_keys), out_keys=["action"])


def mlp_gaussian_actor(in_keys: Sequence[str], in_dim: int, action_dim: int, hidden: Sequence[int]) -> TensorDictModule:
    """``TensorDictModule(MLPGaussianActor)`` reading ``in_keys``: ``-> (loc, scale)``."""
    net = MLPGaussianActor(in_dim, action_dim, hidden)
    return TensorDictModule(net, in_keys=list(in_keys), out_keys=["loc", "scale"])


def mlp_critic(in_keys: Sequence[str], in_dim: int, hidden: Sequence[int]) -> TensorDictModule:
    """``TensorDictModule(MLPCritic)`` reading ``[*in_keys, "action"]``; ``in_dim`` includes the action."""
    return TensorDictModule(MLPCritic(in_dim, hidden), in_keys=[*in_keys, "action"], out_keys=["state_action_value"])


def hyper_value(obs_dim: int, params_dim: int, **kwargs) -> TensorDictModule:
    """``TensorDictModule(HyperValue)``: ``(observation, params) -> state_value``."""
    return TensorDictModule(
        HyperValue(obs_dim, params_dim, **kwargs), in_keys=list(CONTEXT_KEYS), out_keys=["state_value"]
    )


def mlp_value(in_keys: Sequence[str], in_dim: int, hidden: Sequence[int]) -> TensorDictModule:
    """``TensorDictModule(MLPCritic)`` reading ``in_keys`` (no action): ``-> state_value``."""
    return TensorDictModule(MLPCritic(in_dim, hidden), in_keys=list(in_keys), out_keys=["state_value"])

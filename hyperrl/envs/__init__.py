"""Batched TorchRL environments of the parametric systems. Knows nothing of agents."""

from __future__ import annotations

from hyperrl.envs.base import ParametricEnv, Transition
from hyperrl.envs.factory import SYSTEMS, make_env, resolve_system
from hyperrl.envs.gyre import GyreEnv
from hyperrl.envs.ks import KSEnv

__all__ = ["ParametricEnv", "Transition", "KSEnv", "GyreEnv", "SYSTEMS", "make_env", "resolve_system"]

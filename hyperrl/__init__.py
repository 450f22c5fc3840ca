"""HypeRL: hypernetwork-based reinforcement learning for parametrized dynamical systems, on TorchRL.

Importing the package registers the gymnasium ids ``hyperrl/KuramotoSivashinsky-v0``,
``hyperrl/KuramotoSivashinskyParam-v0``, ``hyperrl/DoubleGyre-v0`` and ``hyperrl/DoubleGyreParam-v0``.
``hyperrl.load_policy(path)`` loads a trained actor from its ``actor.pt`` (or its run folder).
"""

from __future__ import annotations

from typing import Any

from hyperrl.envs.gymnasium_env import register_gymnasium_envs

register_gymnasium_envs()

__version__ = "0.1.0"
__all__ = ["__version__", "load_policy"]


def __getattr__(name: str) -> Any:
    # Loaded on first use: the policy file needs the agents and nets, which plain env users do not.
    if name == "load_policy":
        from hyperrl.agents.policy import load_policy

        return load_policy
    raise AttributeError(f"module 'hyperrl' has no attribute {name!r}")

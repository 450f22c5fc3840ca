"""HypeRL: hypernetwork-based reinforcement learning for parametrized dynamical systems, on TorchRL.

Importing the package registers the gymnasium ids ``hyperrl/KuramotoSivashinsky-v0``,
``hyperrl/KuramotoSivashinskyParam-v0``, ``hyperrl/DoubleGyre-v0`` and ``hyperrl/DoubleGyreParam-v0``.
"""

from __future__ import annotations

from hyperrl.envs.gymnasium_env import register_gymnasium_envs

register_gymnasium_envs()

__version__ = "0.1.0"
__all__ = ["__version__"]

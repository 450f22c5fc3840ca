"""The agents: one file per family over a shared config and base.

- :mod:`~hyperrl.agents.config`: :class:`AgentConfig` and the registry :data:`AGENTS`;
- :mod:`~hyperrl.agents.base`: :class:`Agent` (actor, critics, exploration, loss, optimisers), :func:`build_agent`;
- :mod:`~hyperrl.agents.td3`, :mod:`~hyperrl.agents.sac`: each family's loss and update;
- :mod:`~hyperrl.agents.shac`: SHAC, learning through the system's differentiable transition;
- :mod:`~hyperrl.agents.dagger`: DAgger, learning by imitation of a teacher (the training loop's MPC);
- :mod:`~hyperrl.agents.policy`: the portable policy file ``actor.pt``.
"""

from hyperrl.agents.base import Agent, Optimizers, build_actor, build_agent, env_dims
from hyperrl.agents.config import AGENTS, ALGORITHMS, AgentConfig, agent_config

__all__ = [
    "AGENTS",
    "ALGORITHMS",
    "Agent",
    "AgentConfig",
    "Optimizers",
    "agent_config",
    "build_actor",
    "build_agent",
    "env_dims",
]

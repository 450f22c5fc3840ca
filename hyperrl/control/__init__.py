"""Model-based optimal control through the differentiable dynamics: the yardstick for the trained agents.

``open_loop`` optimises each instance's whole episode of actions; ``mpc`` re-plans a receding horizon
from the env's true state (cross-entropy sampling on the gyre, with an optional gradient polish; Adam on KS
and, by default, on any other system). Both plan through the system's pure transition
(:meth:`hyperrl.envs.ParametricEnv.transition`), so every system that has one can be planned for, and
return the rollout of their actions through the real env. ``python -m hyperrl.control RUN... --episodes
N --out DIR`` compares every trained policy found with MPC, open loop, zero and random control on the same
instances (``oc_gap.csv``). Nothing else in the package imports this layer.
"""

from __future__ import annotations

from hyperrl.control.core import (
    CRUDE_MPC,
    DEFAULT_MPC,
    drive,
    mpc,
    mpc_settings,
    open_loop,
    policy_rollout,
    replay,
    start_state,
)
from hyperrl.control.models import GyreModel, KSModel, TransitionModel, horizon_return, planning_model
from hyperrl.control.planners import PlannerSettings, cem_plan, gradient_plan, plan, pursuit_plan

__all__ = [
    "open_loop",
    "mpc",
    "replay",
    "drive",
    "policy_rollout",
    "start_state",
    "mpc_settings",
    "DEFAULT_MPC",
    "CRUDE_MPC",
    "PlannerSettings",
    "TransitionModel",
    "GyreModel",
    "KSModel",
    "planning_model",
    "horizon_return",
    "gradient_plan",
    "cem_plan",
    "pursuit_plan",
    "plan",
]

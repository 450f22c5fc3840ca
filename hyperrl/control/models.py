"""Planning models: a system's own transition, with what a planner needs to know about that system.

A planner simulates many candidate action sequences from the env's true current state without touching the
env. It does so through the system's pure transition, :meth:`hyperrl.envs.ParametricEnv.transition` (the
function the env's own ``_step`` calls, so the planner's model *is* the env), on tensors with arbitrary leading
dimensions ``(*batch, *candidates)``: autograd differentiates through it and one call evaluates a whole
population of plans. A planning model adds only what is about planning: the system's MPC defaults, a smooth
stand-in for its termination (for gradients) and a rough cost-to-go at the horizon.
:class:`TransitionModel` is the generic one, for any system with a transition (a user's own included);
:class:`GyreModel` and :class:`KSModel` are tuned for the library's systems, which name them by import path
(``planning_model``). Only :func:`horizon_return` (and the env's real ``step``, for the final rollout) is used
by the planners.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import torch

from hyperrl.envs import GyreEnv, KSEnv, ParametricEnv
from hyperrl.envs.base import Transition
from hyperrl.envs.factory import import_object, system_label

__all__ = [
    "TransitionModel", "GyreModel", "KSModel", "PlanningModel", "planning_model", "planning_model_class",
    "horizon_return",
]  # fmt: skip


@dataclass(eq=False)
class TransitionModel:
    """Any system with a :meth:`~hyperrl.envs.ParametricEnv.transition`, planned for through it.

    Gradient MPC by default (60 Adam steps through the transition on a 30-step horizon, re-planned every 5
    steps), no cost-to-go at the horizon and the exact termination. A system's own planning model subclasses
    this and overrides the class attributes and methods that its physics makes worth tuning.

    Example:
        >>> import torch
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[3], seed=0)
        >>> td = env.reset()
        >>> out = TransitionModel(env).transition(env.state, 0, torch.zeros(3, 2), td["params"])
        >>> out.next_state.shape, out.reward.shape
        (torch.Size([3, 2]), torch.Size([3]))
    """

    env: ParametricEnv

    # Measured on the reaction-diffusion example (examples/reaction_diffusion), whose exact optimum is LQR: on 32
    # episodes of its training range this comes within 0.3% of the optimal cost. 15 iterations on a 20-step
    # horizon lose 8%, 30 on 20 steps 2%; a 50-step horizon (the whole episode) loses more than 30 steps (the
    # unstable modes make the long-horizon gradient ill-conditioned for Adam).
    #: Keywords of :class:`hyperrl.control.PlannerSettings`: what ``mpc`` does by default for this system.
    mpc_defaults: ClassVar[dict[str, Any]] = {"horizon": 30, "iterations": 60, "replan_every": 5, "lr": 0.1}
    #: A cheap gradient-only planner, the figure an MPC setting has to beat.
    crude_mpc: ClassVar[dict[str, Any]] = {"horizon": 10, "iterations": 15, "replan_every": 5, "lr": 0.1}
    #: Whether ``python -m hyperrl.control --open-loop auto`` also optimises whole episodes open loop.
    open_loop_by_default: ClassVar[bool] = False

    @classmethod
    def from_env(cls, env: ParametricEnv) -> TransitionModel:
        return cls(env)

    @property
    def action_dim(self) -> int:
        return self.env.action_dim

    @property
    def max_steps(self) -> int:
        return self.env.max_steps

    def transition(
        self, state: torch.Tensor, step_count: int, action: torch.Tensor, params: torch.Tensor
    ) -> Transition:
        """The system's transition (:meth:`hyperrl.envs.ParametricEnv.transition`) of control step ``step_count``."""
        return self.env.transition(state, step_count, action, params)

    def soft_alive(self, state: torch.Tensor, params: torch.Tensor, temperature: float) -> torch.Tensor:
        """A smooth stand-in for "the episode goes on" after reaching ``state``; here always 1."""
        return torch.ones(state.shape[:-1], dtype=state.dtype, device=state.device)

    def cost_to_go(self, state: torch.Tensor, step_count: int, params: torch.Tensor) -> torch.Tensor:
        """An estimate of the cost left when a plan ends in ``state`` at step ``step_count``; here 0."""
        return torch.zeros(state.shape[:-1], dtype=state.dtype, device=state.device)


@dataclass(eq=False)
class GyreModel(TransitionModel):
    """Planning the controlled double gyre of :class:`~hyperrl.envs.GyreEnv`: cross-entropy sampling by default.

    State: the particle position ``(..., 2)``; params ``[x_target, y_target, A, omega]``.

    Example:
        >>> import torch
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[3], seed=0)
        >>> model = planning_model(env)
        >>> td = env.reset()
        >>> out = model.transition(env.state, 0, torch.zeros(3, 2), td["params"])
        >>> out.next_state.shape, out.reward.shape
        (torch.Size([3, 2]), torch.Size([3]))
    """

    env: GyreEnv

    # The MPC defaults (keywords of hyperrl.control.PlannerSettings), chosen by measurement (README of
    # docs/results/cpu-quick/optimal-control). Cross-entropy sampling: 1024 smooth candidate plans of 150
    # steps per instance, 4 refits per re-planning, a quarter of the samples kept at the initial spread
    # (restarts), the pursuit plan as an extra candidate and a straight-run cost-to-go at the horizon. 256
    # candidates missed a better route on some instances; 2048 gain 0.05%. A gradient polish of the best
    # plans (gradient_steps > 0) did not pay (no better return at 3x the compute), so it is off by default
    # (benchmarks/mpc.py).
    mpc_defaults: ClassVar[dict[str, Any]] = {
        "horizon": 150,
        "iterations": 4,
        "replan_every": 5,
        "candidates": 1024,
        "elites": 16,
        "knot_spacing": 10,
        "init_std": 0.8,
        "min_std": 0.05,
        "explore": 0.25,
        "gradient_steps": 0,
        "refine": 4,
        "lr": 0.1,
        "terminal_weight": 1.0,
        "pursuit": True,
    }
    # A crude gradient-only planner: the figure a planner must beat.
    crude_mpc: ClassVar[dict[str, Any]] = {"horizon": 60, "iterations": 25, "replan_every": 10, "lr": 0.1}
    # The full-episode open loop is worth running here (python -m hyperrl.control --open-loop auto).
    open_loop_by_default: ClassVar[bool] = True

    def soft_alive(self, state: torch.Tensor, params: torch.Tensor, temperature: float) -> torch.Tensor:
        """A smooth stand-in for "not yet at the goal": ``sigmoid((d^2 - tol) / temperature)``.

        The true termination is a step function of the distance, so its gradient is zero almost
        everywhere; the sigmoid lets a gradient planner see that entering the goal disc ends the costs.
        """
        d2 = torch.sum((state - params[..., :2]) ** 2, dim=-1)
        return torch.sigmoid((d2 - self.env.goal_tolerance) / temperature)

    def cost_to_go(self, state: torch.Tensor, step_count: int, params: torch.Tensor) -> torch.Tensor:
        """A rough estimate of the cost left after a plan ends at step ``step_count``: a straight run to the target.

        At distance ``d`` a particle moving at the control speed ``s = speed dt`` per step needs
        ``n = d / s`` steps (fewer if the episode ends first) and pays ``sum_j (d - j s)^2 + alpha`` on
        the way. The flow is ignored: this only tells a finite-horizon planner that ending far from the
        target costs more than the horizon shows.
        """
        remaining = max(self.max_steps - step_count, 0)
        d = torch.sqrt(torch.sum((state - params[..., :2]) ** 2, dim=-1))
        s = self.env.speed * self.env.dt
        n = torch.clamp(d / s, max=float(remaining))
        # sum_{j=0}^{n-1} (d - j s)^2 in closed form, with n continuous.
        path = n * d**2 - d * s * n * (n - 1) + s**2 * (n - 1) * n * (2 * n - 1) / 6
        return torch.clamp(path, min=0.0) + self.env.alpha * n


@dataclass(eq=False)
class KSModel(TransitionModel):
    """Planning the controlled KS equation of :class:`~hyperrl.envs.KSEnv`: gradient MPC through the solver.

    State: the full grid state ``(..., n_points)``; params ``[y_ref, nu]``.

    Example:
        >>> import torch
        >>> from hyperrl.envs import KSEnv
        >>> env = KSEnv(batch_size=[2], seed=0, burn_in=1.0)
        >>> td = env.reset()
        >>> planning_model(env).transition(env.state, 0, torch.zeros(2, 8), td["params"]).next_state.shape
        torch.Size([2, 64])
    """

    env: KSEnv

    # Gradient MPC: 15 Adam steps (lr 0.3, tanh actions) on a 40-step (8 time units) horizon, re-planned every
    # 5 steps from the shifted plan. Horizons of 10 and 20 lose 12% and 1.6%, a horizon of 80 loses 15% (the
    # chaotic landscape gets rough), truncating the gradient to 10-step windows loses 17%, lr 0.1 loses 7%,
    # 30 iterations gain 0.9% (benchmarks/mpc.py, 16 instances of 200 steps).
    mpc_defaults: ClassVar[dict[str, Any]] = {"horizon": 40, "iterations": 15, "replan_every": 5, "lr": 0.3}
    crude_mpc: ClassVar[dict[str, Any]] = {"horizon": 10, "iterations": 15, "replan_every": 5, "lr": 0.1}
    # On KS the full-episode open loop is hopeless (README of docs/results/cpu-quick/optimal-control).
    open_loop_by_default: ClassVar[bool] = False

    def cost_to_go(self, state: torch.Tensor, step_count: int, params: torch.Tensor) -> torch.Tensor:
        """The state cost of the last state, held for the rest of the episode (a deviation of the mean persists)."""
        remaining = max(self.max_steps - step_count, 0)
        return remaining * torch.mean((state - params[..., :1]) ** 2, dim=-1)


PlanningModel = TransitionModel


def planning_model_class(env_cls: type[ParametricEnv]) -> type[TransitionModel]:
    """The planning model class of an env class: the one it names (``planning_model``), else the generic one.

    Raises ``ValueError`` ``<system> has no transition to plan through`` for a class without a
    :meth:`~hyperrl.envs.ParametricEnv.transition`.

    Example:
        >>> from hyperrl.envs import KSEnv
        >>> planning_model_class(KSEnv).__name__
        'KSModel'
    """
    if not env_cls.has_transition():
        raise ValueError(f"{system_label(env_cls)} has no transition to plan through")
    if env_cls.planning_model is None:
        return TransitionModel
    return import_object(env_cls.planning_model)


def planning_model(env: ParametricEnv) -> TransitionModel:
    """The planning model of ``env``: the class of :func:`planning_model_class`, built by ``from_env(env)``."""
    return planning_model_class(type(env)).from_env(env)


def horizon_return(
    model: PlanningModel,
    state: torch.Tensor,
    k0: int,
    actions: torch.Tensor,
    params: torch.Tensor,
    *,
    terminal_weight: float = 0.0,
    soft_termination: float | None = None,
    gradient_window: int | None = None,
) -> torch.Tensor:
    """The return of the plans ``actions`` ``(..., H, action_dim)`` from ``state`` at control step ``k0``.

    ``state`` and ``params`` broadcast against ``actions[..., 0, :]``. Rewards after the episode's last step
    (``k >= max_steps``) do not count. With ``soft_termination=None`` the goal termination is exact (a
    terminated plan collects no further reward, as in the env); with a temperature it is the model's smooth
    ``soft_alive`` (:meth:`GyreModel.soft_alive`), for gradients. ``terminal_weight`` times the model's
    ``cost_to_go`` of the last state is subtracted from plans that are still running when the horizon ends.
    ``gradient_window``
    truncates backpropagation through time: the state is detached every ``gradient_window`` steps, so an
    action's gradient sees the costs of its own window only (the value is unchanged). On a chaotic system
    this bounds the growth of the gradient with the horizon.

    Example:
        >>> import torch
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[4], seed=0)
        >>> td = env.reset()
        >>> plans = torch.zeros(4, 16, 30, 2)  # 16 candidate plans of 30 steps per instance
        >>> horizon_return(planning_model(env), env.state[:, None], 0, plans, td["params"][:, None]).shape
        torch.Size([4, 16])
    """
    horizon = actions.shape[-2]
    steps = min(horizon, max(model.max_steps - k0, 0))
    batch_shape = torch.broadcast_shapes(actions.shape[:-2], state.shape[:-1], params.shape[:-1])
    alive = torch.ones(batch_shape, dtype=actions.dtype, device=actions.device)
    total = torch.zeros(batch_shape, dtype=actions.dtype, device=actions.device)
    for j in range(steps):
        if gradient_window and j and j % gradient_window == 0:
            state = state.detach()
        out = model.transition(state, k0 + j, actions[..., j, :], params)
        state = out.next_state
        total = total + alive * out.reward
        if soft_termination is None:
            alive = alive * (~out.terminated).to(alive.dtype)
        else:
            alive = alive * model.soft_alive(state, params, soft_termination)
    if terminal_weight:
        total = total - terminal_weight * alive * model.cost_to_go(state, k0 + steps, params)
    return total

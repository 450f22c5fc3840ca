"""Open-loop optimal control and receding-horizon MPC of the envs, rolled out through the real env.

Planning happens through the system's differentiable transition (:mod:`hyperrl.control.models`); what is
returned is always the rollout of the chosen actions through the env's own ``step``, with the keys and shape of
``env.rollout`` (``(*batch, T)``), so a planner that exploits a flaw of its model is caught there. Rows are
not reset when their episode ends (a gyre particle at its goal, a diverged KS state):
:func:`hyperrl.envs.rollouts.rollout_returns` counts each row's first episode, as for any rollout.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable
from dataclasses import replace

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.envs.utils import step_mdp
from tqdm.auto import tqdm

from hyperrl.control.models import planning_model, planning_model_class
from hyperrl.control.planners import PlannerSettings, gradient_plan, plan
from hyperrl.envs import SYSTEMS, ParametricEnv

__all__ = [
    "DEFAULT_MPC",
    "default_mpc",
    "CRUDE_MPC",
    "mpc_settings",
    "open_loop",
    "mpc",
    "replay",
    "drive",
    "policy_rollout",
]

logger = logging.getLogger(__name__)


def default_mpc(env_cls: type[ParametricEnv]) -> PlannerSettings:
    """The MPC defaults of a system: its planning model's ``mpc_defaults`` (``ValueError`` without a transition).

    Example:
        >>> from hyperrl.envs import KSEnv
        >>> default_mpc(KSEnv).horizon
        40
    """
    return PlannerSettings(**planning_model_class(env_cls).mpc_defaults)


# The library's own systems' MPC defaults by short name, read from their planning models.
DEFAULT_MPC: dict[str, PlannerSettings] = {name: default_mpc(cls) for name, cls in SYSTEMS.items()}
# Crude gradient-only planners, one per system: the figures a planner must beat.
CRUDE_MPC: dict[str, PlannerSettings] = {
    name: PlannerSettings(**planning_model_class(cls).crude_mpc) for name, cls in SYSTEMS.items()
}


def mpc_settings(env: ParametricEnv, **overrides) -> PlannerSettings:
    """The default MPC settings of ``env``'s system with ``overrides`` (``None`` values are ignored).

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> mpc_settings(GyreEnv(batch_size=[2], seed=0), horizon=40).horizon
        40
    """
    settings = replace(default_mpc(type(env)), **{k: v for k, v in overrides.items() if v is not None})
    settings.validate()
    return settings


def _start(env: ParametricEnv, td: TensorDictBase | None) -> tuple[TensorDictBase, int]:
    """The reset tensordict to start from (``env.reset()`` when not given) and the common step index."""
    if td is None:
        td = env.reset()
    counts = env._step_count
    if not bool((counts == counts[0]).all()):
        raise ValueError("hyperrl.control: all instances must be at the same step; pass a fresh env.reset()")
    return td, int(counts[0])


def drive(
    env: ParametricEnv,
    td: TensorDictBase,
    act: Callable[[TensorDictBase, int], torch.Tensor],
    *,
    steps: int,
    progress: bool = False,
    desc: str = "",
) -> tuple[TensorDictBase, float]:
    """Step the real env ``steps`` times from ``td`` with ``act(td, k) -> action``; ``(rollout, controller s)``.

    The rollout has ``env.rollout``'s keys and shape ``(*batch, steps)``. The second value is the wall
    CPU time of this process spent inside ``act`` (the controller's online compute), in seconds: on a
    shared machine the wall time also counts the time other processes held the cores, CPU time does not.
    """
    records = []
    seconds = 0.0
    batch_dims = len(env.batch_size)
    for k in tqdm(range(steps), desc=desc, disable=not progress, leave=False):
        start = time.process_time()
        action = act(td, k)
        seconds += time.process_time() - start
        td = td.clone(False)
        td.set("action", action.detach().to(env.device, env.dtype).reshape(*env.batch_size, env.action_dim))
        td = env.step(td)
        records.append(td)
        td = step_mdp(td, keep_other=True)
    return torch.stack(records, dim=batch_dims).contiguous(), seconds


def replay(env: ParametricEnv, td: TensorDictBase | None, actions: torch.Tensor) -> TensorDictBase:
    """Roll the action sequence ``actions`` ``(*batch, T, action_dim)`` out through the real env from ``td``.

    Example:
        >>> import torch
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[3], seed=0, max_steps=5)
        >>> replay(env, env.reset(), torch.zeros(3, 5, 2))["next", "reward"].shape
        torch.Size([3, 5, 1])
    """
    td, _ = _start(env, td)
    flat = actions.reshape(env.n_envs, -1, env.action_dim)
    rollout, _ = drive(env, td, lambda _td, k: flat[:, k], steps=flat.shape[1])
    return rollout


@torch.no_grad()
def policy_rollout(
    env: ParametricEnv, td: TensorDictBase | None, policy, *, progress: bool = False
) -> tuple[TensorDictBase, float]:
    """The deterministic ``policy``'s episode from ``td``; ``(rollout, CPU seconds in the policy)``."""
    td, k0 = _start(env, td)

    def act(current: TensorDictBase, _k: int) -> torch.Tensor:
        return policy(current.clone(False))["action"]

    with set_exploration_type(ExplorationType.DETERMINISTIC):
        return drive(env, td, act, steps=env.max_steps - k0, progress=progress, desc="policy")


def _flat_state(env: ParametricEnv) -> torch.Tensor:
    return env.state.reshape(env.n_envs, env.state_dim)


def _flat_params(td: TensorDictBase, env: ParametricEnv) -> torch.Tensor:
    return td["params"].reshape(env.n_envs, env.params_dim).to(env.dtype)


def open_loop(
    env: ParametricEnv,
    td: TensorDictBase | None = None,
    iterations: int = 150,
    lr: float = 0.1,
    *,
    soft_termination: float | None = None,
    return_seconds: bool = False,
    progress: bool = False,
) -> TensorDictBase:
    """Optimise each instance's whole episode of actions by Adam through the model, then roll it out.

    From the reset tensordict ``td`` (``env.reset()`` when ``None``, so a seeded env gives the instances a
    policy would face) and the env's true initial state, ``iterations`` Adam steps (cosine-annealed
    learning rate ``lr``) on tanh-parametrised actions maximise the return of the full episode. The best
    iterate is rolled out through the real env's ``step``; the rollout has ``env.rollout``'s keys and shape
    ``(*batch, T)``. ``soft_termination`` is the gyre goal surrogate's temperature for the gradient (``None``:
    the exact, piecewise-constant termination). With ``return_seconds`` the result is
    ``(rollout, planning CPU seconds)``; ``progress`` shows a progress bar over the iterations.

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[4], seed=0, max_steps=20)
        >>> out = open_loop(env, iterations=10)
        >>> out["next", "reward"].sum(-2).shape
        torch.Size([4, 1])
    """
    if not (isinstance(iterations, int) and iterations >= 0):
        raise ValueError(f"open_loop: iterations must be an integer >= 0, got {iterations!r}")
    if not (lr > 0 and math.isfinite(lr)):
        raise ValueError(f"open_loop: lr must be a positive number, got {lr!r}")
    td, k0 = _start(env, td)
    model = planning_model(env)
    horizon = env.max_steps - k0
    start = time.process_time()
    zeros = torch.zeros(env.n_envs, 1, horizon, env.action_dim, dtype=env.dtype, device=env.device)
    plans, _ = gradient_plan(
        model,
        _flat_state(env),
        k0,
        zeros,
        _flat_params(td, env),
        steps=iterations,
        lr=lr,
        soft_termination=soft_termination,
        progress=progress,
    )
    seconds = time.process_time() - start
    rollout = replay(env, td, plans[:, 0])
    return (rollout, seconds) if return_seconds else rollout


def mpc(
    env: ParametricEnv,
    td: TensorDictBase | None = None,
    horizon: int | None = None,
    iterations: int | None = None,
    replan_every: int | None = None,
    *,
    settings: PlannerSettings | None = None,
    seed: int = 0,
    progress: bool = False,
    return_seconds: bool = False,
    **overrides,
) -> TensorDictBase:
    """Receding-horizon model-predictive control of every instance of ``env``, through the real env.

    Every ``replan_every`` steps, for the instances still running, the planner optimises the next
    ``horizon`` actions from the env's true current state (MPC is an oracle with model access: the full
    KS state, the gyre's position, time and mu), warm-started from the previous plan shifted by the
    actions taken; the first ``replan_every`` actions are applied through ``env.step``. ``None`` arguments
    take the system's :data:`DEFAULT_MPC` (gyre: cross-entropy sampling, gradient polish off; KS:
    gradient only); ``settings`` replaces those defaults, ``overrides`` are further
    :class:`~hyperrl.control.planners.PlannerSettings` fields. ``seed`` seeds the sampling. Returns the
    rollout (``env.rollout``'s keys, shape ``(*batch, T)``), or ``(rollout, planning CPU seconds)`` with
    ``return_seconds``.

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[2], seed=0, max_steps=20)
        >>> out = mpc(env, horizon=10, iterations=2, replan_every=5, candidates=16, elites=4)
        >>> out["next", "reward"].shape
        torch.Size([2, 20, 1])
    """
    base = settings if settings is not None else default_mpc(type(env))
    given = {"horizon": horizon, "iterations": iterations, "replan_every": replan_every, **overrides}
    unknown = set(given) - set(PlannerSettings.__dataclass_fields__)
    if unknown:
        raise ValueError(f"mpc: unknown settings {sorted(unknown)}")
    settings = replace(base, **{k: v for k, v in given.items() if v is not None})
    settings.validate()
    td, k0 = _start(env, td)
    model = planning_model(env)
    params = _flat_params(td, env)
    generator = torch.Generator(device=env.device)
    generator.manual_seed(int(seed))
    running_plan = torch.zeros(env.n_envs, settings.horizon, env.action_dim, dtype=env.dtype, device=env.device)
    finished = torch.zeros(env.n_envs, dtype=torch.bool, device=env.device)

    def act(current: TensorDictBase, k: int) -> torch.Tensor:
        nonlocal running_plan, finished
        if k > 0:
            finished = finished | current["done"].reshape(env.n_envs)
        if k % settings.replan_every == 0:
            rows = torch.nonzero(~finished).squeeze(-1)
            if rows.numel():
                # Plan only for the instances whose episode is still running: finished ones are left alone.
                running_plan[rows] = plan(
                    model, _flat_state(env)[rows], k0 + k, running_plan[rows], params[rows], settings, generator
                )
        action = running_plan[:, 0].clone()
        # Warm start: shift by one step, repeating the last action at the end of the horizon.
        running_plan = torch.cat((running_plan[:, 1:], running_plan[:, -1:]), dim=1)
        return torch.where(finished[:, None], torch.zeros_like(action), action)

    rollout, seconds = drive(env, td, act, steps=env.max_steps - k0, progress=progress, desc="mpc")
    return (rollout, seconds) if return_seconds else rollout


def start_state(env: ParametricEnv, td: TensorDictBase) -> TensorDict:
    """The instances of a reset: ``params`` and the full initial ``state``, for ``env.reset`` to repeat them."""
    return TensorDict(
        {"params": td["params"].clone(), "state": env.state.clone()}, batch_size=env.batch_size, device=env.device
    )

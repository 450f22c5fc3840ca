"""Batched TorchRL environment: drive the forced Kuramoto–Sivashinsky state to a reference value."""

from __future__ import annotations

import math
import warnings

import torch
from tensordict import TensorDictBase

from hyperrl.dynamics import KSSolver
from hyperrl.envs.base import ParametricEnv, Transition

__all__ = ["KSEnv"]


class KSEnv(ParametricEnv):
    """Control of the parametric KS equation with 8 Gaussian actuators (paper section 4.1).

    Each episode draws ``mu = [y_ref, nu]`` uniformly from ``y_ref_range`` x ``nu_range``, starts
    from a random smooth state, runs ``burn_in`` time units uncontrolled at that ``nu`` (so the state
    sits on the chaotic attractor), then lasts ``max_steps`` control steps of ``frame_skip`` solver
    steps each. The reward is ``-mean_x (y_k - y_ref)^2 - alpha mean_i a_i^2`` on the state *before*
    the action. The observation is the state at ``n_sensors`` points collocated with the actuators.

    A fixed value is a range with equal ends: ``nu_range=(0.0, 0.0)`` is the paper's ``ks`` task,
    ``nu_range=(-0.25, 0.25)`` its ``ks_param`` task.

    ``reset(td)`` takes ``td["params"]`` (shape ``(*batch, 2)``) instead of sampling it and, when
    ``td["state"]`` (``(*batch, n_points)``) is given, uses it as the state at the start of control
    (no burn-in). Rows whose state becomes non-finite end their episode (``truncated``) with a
    warning and keep their last finite state, so no NaN reaches an agent or a replay buffer.

    Example:
        >>> from hyperrl.envs import KSEnv
        >>> env = KSEnv(nu_range=(-0.25, 0.25), batch_size=[4], seed=0, burn_in=10.0)
        >>> td = env.rollout(3)
        >>> td["next", "observation"].shape
        torch.Size([4, 3, 8])
    """

    param_names = ("y_ref", "nu")
    physical_params = ("nu",)
    params_dim = 2
    system_name = "ks"
    # The generalization maps' axes, wider than the training ranges on purpose.
    map_axes = (("nu", -0.5, 0.5), ("y_ref", -4.0, 4.0))
    map_episodes_per_cell = 16
    planning_model = "hyperrl.control.models.KSModel"
    identification_problem = "hyperrl.estimation.sysid.KSStateFit"
    rollout_figures = "hyperrl.evaluation.plots.ks_rollout_figures"
    # SHAC's window: no gradient growth beyond h^2 up to the 128 steps measured (gradient-health/), despite the chaos.
    shac_window = 128
    # ``frame_skip`` is implemented in :meth:`_step` (``solver.advance(..., frame_skip)``). Without this
    # flag torchrl >= 0.15 sees ``self.frame_skip > 1`` and wraps the env in a FrameSkipTransform,
    # which would repeat every action twice more (4 solver steps per control step, 500-step episodes).
    _has_frame_skip = True

    def __init__(
        self,
        *,
        nu_range: tuple[float, float] = (0.0, 0.0),
        y_ref_range: tuple[float, float] = (-3.0, 3.0),
        n_sensors: int = 8,
        n_actuators: int = 8,
        length: float = 22.0,
        n_points: int = 64,
        dt: float = 0.1,
        actuator_width: float = 0.8,
        frame_skip: int = 2,
        max_steps: int = 1000,
        burn_in: float = 100.0,
        alpha: float = 0.1,
        init_amplitude: float = 0.1,
        batch_size: torch.Size | list[int] | int | None = None,
        device: torch.device | str | None = "cpu",
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        name = type(self).__name__
        self.nu_range = self._range("nu_range", nu_range, name)
        self.y_ref_range = self._range("y_ref_range", y_ref_range, name)
        if not (isinstance(n_sensors, int) and n_sensors >= 1 and n_points % n_sensors == 0):
            raise ValueError(f"{name}: n_sensors={n_sensors} must be a positive divisor of n_points={n_points}")
        if not (isinstance(frame_skip, int) and frame_skip >= 1):
            raise ValueError(f"{name}: frame_skip must be an integer >= 1, got {frame_skip}")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"{name}: max_steps must be an integer >= 1, got {max_steps}")
        if not (burn_in >= 0 and math.isfinite(burn_in)):
            raise ValueError(f"{name}: burn_in must be a non-negative time, got {burn_in}")
        for key, value in (("alpha", alpha), ("init_amplitude", init_amplitude)):
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: {key} must be a finite number >= 0, got {value}")
        # The solver validates dt, n_points, the actuators and the device before any work is done.
        self.solver = KSSolver(length, n_points, dt, n_actuators, actuator_width, dtype=dtype, device=device)
        self.n_sensors = n_sensors
        self.obs_dim = n_sensors
        self.action_dim = n_actuators
        self.state_dim = n_points
        self.frame_skip = frame_skip
        self.max_steps = max_steps
        self.burn_in_steps = round(burn_in / dt)
        self.alpha = float(alpha)
        self.init_amplitude = float(init_amplitude)
        stride = n_points // n_sensors
        self.sensor_index = torch.arange(n_sensors, device=self.solver.device) * stride + stride // 2
        super().__init__(batch_size=batch_size, device=self.solver.device, seed=seed, dtype=dtype)
        self._y = torch.zeros(self.n_envs, n_points, dtype=dtype, device=self.device)

    @property
    def state(self) -> torch.Tensor:
        """The full KS state on the grid, ``(*batch_size, n_points)``."""
        return self._y.reshape(*self.batch_size, self.state_dim).clone()

    @property
    def control_interval(self) -> float:
        return self.frame_skip * self.solver.dt

    def _sample_params(self, n: int) -> torch.Tensor:
        return torch.stack((self._uniform(n, self.y_ref_range), self._uniform(n, self.nu_range)), dim=-1)

    def _random_smooth_state(self, n: int) -> torch.Tensor:
        # Random combination of the four longest waves: smooth, zero-mean, and small, so that the
        # burn-in (not the initial draw) decides where on the attractor the episode starts.
        modes = torch.arange(1, 5, device=self.device, dtype=self.dtype)
        phase = 2 * math.pi * modes[:, None] * self.solver.x[None, :] / self.solver.length
        coeffs = torch.randn(n, 2, 4, generator=self._rng, device=self.device, dtype=self.dtype)
        y = coeffs[:, 0] @ torch.cos(phase) + coeffs[:, 1] @ torch.sin(phase)
        return self.init_amplitude * y

    def _burn_in(self, y: torch.Tensor, nu: torch.Tensor) -> torch.Tensor:
        if self.burn_in_steps:
            no_action = torch.zeros(y.shape[0], self.action_dim, dtype=self.dtype, device=self.device)
            y = self.solver.advance(y, no_action, nu, self.burn_in_steps)
            if not torch.isfinite(y).all():
                raise FloatingPointError(f"{type(self).__name__}: the uncontrolled burn-in diverged")
        return y

    def _reset_rows(self, rows: torch.Tensor, state: torch.Tensor | None) -> None:
        if state is not None:
            self._y[rows] = state
            return
        self._y[rows] = self._burn_in(self._random_smooth_state(rows.numel()), self._params[rows, 1])

    def _shared_states(self, params: torch.Tensor, cells: int, episodes: int) -> torch.Tensor:
        y0 = self._random_smooth_state(episodes).expand(cells, episodes, self.state_dim)
        return self._burn_in(y0.reshape(cells * episodes, self.state_dim), params[:, 1])

    def observe(self, state: torch.Tensor, step_count: torch.Tensor | int, params: torch.Tensor) -> torch.Tensor:
        """The state at the ``n_sensors`` equally spaced sensors."""
        return state[..., self.sensor_index]

    def _observe(self) -> torch.Tensor:
        return self.observe(self._y, self._step_count, self._params).reshape(*self.batch_size, self.obs_dim)

    def transition(
        self, state: torch.Tensor, step_count: torch.Tensor | int, action: torch.Tensor, params: torch.Tensor
    ) -> Transition:
        """``frame_skip`` solver steps with the action held (the env's step); KS never terminates.

        The costs are those of the state before the step. The solver computes in the env's dtype. The next
        state is the solver's even where it is no longer finite: ending such an episode and keeping the last
        finite state is the env's guard (:meth:`_step`), not physics, and a planner ranks such plans as lost.

        Example:
            >>> import torch
            >>> from hyperrl.envs import KSEnv
            >>> env = KSEnv(batch_size=[2], seed=0, burn_in=1.0)
            >>> td = env.reset()
            >>> out = env.transition(env.state, 0, torch.zeros(2, 8), td["params"])
            >>> out.next_state.shape, out.terminated.tolist()
            (torch.Size([2, 64]), [False, False])
        """
        y_ref, nu = params[..., 0], params[..., 1]
        state_cost = torch.mean((state - y_ref[..., None]) ** 2, dim=-1)
        action_cost = self.alpha * torch.mean(action**2, dim=-1)
        y_next = self.solver.advance(state, action, nu, self.frame_skip)
        return Transition.of(y_next, state_cost, action_cost)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.transition(self._y, self._step_count, self._action(tensordict), self._params)
        y_next = out.next_state
        # Also catch states so large that the next state cost would overflow: a NaN or inf anywhere (or
        # an overflowing square) makes the row's sum of squares non-finite.
        diverged = ~torch.isfinite((y_next * y_next).sum(dim=-1))
        if diverged.any():
            warnings.warn(
                f"KSEnv: the state of {int(diverged.sum())} environment(s) became non-finite; "
                "ending those episodes and keeping their last finite state",
                RuntimeWarning,
                stacklevel=2,
            )
            y_next = torch.where(diverged[:, None], self._y, y_next)
        self._y = y_next
        self._step_count += 1
        truncated = (self._step_count >= self.max_steps) | diverged
        return self._pack_step(out.state_cost, out.action_cost, out.terminated, truncated)

"""Batched TorchRL environment: steer a particle to a target through a (parametric) double-gyre flow."""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from hyperrl.dynamics import DOMAIN, gyre_step
from hyperrl.envs.base import ParametricEnv, Transition

__all__ = ["GyreEnv"]


class GyreEnv(ParametricEnv):
    """Particle navigation in the double gyre (paper section 4.2).

    The particle moves with the flow plus a control velocity ``speed * a`` (``a`` in ``[-1, 1]^2``),
    integrated by RK4 with the true time and clamped to ``[0, 2] x [0, 1]``. Start and target are
    uniform in ``start_range``/``target_range``; ``A`` and ``omega`` are uniform in their ranges
    (equal ends: the fixed ``gyre`` task). The episode terminates when the particle comes within
    ``sqrt(goal_tolerance)`` of the target and is truncated after ``max_steps`` steps.

    observation = ``[x, y, k / max_steps]``, and with ``observe_phase`` also the flow's phase
    ``[sin(omega t), cos(omega t)]`` (``t = k dt``), params = ``[x_target, y_target, A, omega]``, reward =
    ``-|p_k - p_target|^2 - alpha |a_k|^2``. ``reset(td)`` takes ``td["params"]`` and, when given,
    the start position ``td["state"]`` (``(*batch, 2)``).

    Example:
        >>> import math
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(A_range=(0.1, 0.4), omega_range=(2 * math.pi / 10, 2 * math.pi / 2),
        ...               batch_size=[8], seed=0)
        >>> env.rollout(5)["next", "reward"].shape
        torch.Size([8, 5, 1])
    """

    param_names = ("x_target", "y_target", "A", "omega")
    physical_params = ("A", "omega")
    params_dim = 4
    obs_dim = 3
    action_dim = 2
    state_dim = 2
    system_name = "gyre"
    # The generalization maps' axes, wider than the training ranges on purpose.
    map_axes = (("A", 0.05, 0.6), ("omega", 0.3, 4.5))
    map_episodes_per_cell = 32
    planning_model = "hyperrl.control.models.GyreModel"
    identification_problem = "hyperrl.estimation.sysid.GyrePathFit"
    rollout_figures = "hyperrl.evaluation.plots.gyre_rollout_figures"
    # SHAC's window: the gradient's tail blows up from 32 steps on (walls, goal terminations; gradient-health/).
    shac_window = 16
    terminates = True  # an episode ends when the particle reaches its target

    def __init__(
        self,
        *,
        A_range: tuple[float, float] = (0.1, 0.1),
        omega_range: tuple[float, float] = (2 * math.pi / 10, 2 * math.pi / 10),
        eps: float = 0.25,
        start_range: tuple[tuple[float, float], tuple[float, float]] = ((0.1, 1.9), (0.1, 0.9)),
        target_range: tuple[tuple[float, float], tuple[float, float]] = ((0.1, 1.9), (0.1, 0.9)),
        dt: float = 0.1,
        max_steps: int = 800,
        speed: float = 0.2,
        alpha: float = 0.1,
        goal_tolerance: float = 0.005,
        batch_size: torch.Size | list[int] | int | None = None,
        device: torch.device | str | None = "cpu",
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
        observe_phase: bool = False,
    ) -> None:
        name = type(self).__name__
        # The flow oscillates at omega: from k / max_steps alone a policy has to learn sin(omega t) over up to
        # 40 periods of an episode.
        self.observe_phase = bool(observe_phase)
        self.obs_dim = 5 if self.observe_phase else 3
        self.A_range = self._range("A_range", A_range, name)
        self.omega_range = self._range("omega_range", omega_range, name)
        for key, (low, _) in (("A_range", self.A_range), ("omega_range", self.omega_range)):
            if low < 0:  # an amplitude and an angular frequency: a negative one is a sign error, not a new flow
                raise ValueError(f"{name}: {key} must lie in [0, inf), got {getattr(self, key)}")
        self.start_range = self._box("start_range", start_range, name)
        self.target_range = self._box("target_range", target_range, name)
        if not (dt > 0 and math.isfinite(dt)):
            raise ValueError(f"{name}: dt must be a positive finite number, got {dt}")
        if not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"{name}: max_steps must be an integer >= 1, got {max_steps}")
        if not (0 <= eps < 0.5):
            raise ValueError(f"{name}: eps must be in [0, 0.5) for the gyre to stay in the domain, got {eps}")
        for key, value in (("speed", speed), ("alpha", alpha), ("goal_tolerance", goal_tolerance)):
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: {key} must be a non-negative number, got {value}")
        self.eps = float(eps)
        self.dt = float(dt)
        self.max_steps = max_steps
        self.speed = float(speed)
        self.alpha = float(alpha)
        self.goal_tolerance = float(goal_tolerance)
        super().__init__(batch_size=batch_size, device=device, seed=seed, dtype=dtype)
        self._p = torch.zeros(self.n_envs, 2, dtype=dtype, device=self.device)
        self._low = torch.tensor([DOMAIN[0][0], DOMAIN[1][0]], dtype=dtype, device=self.device)
        self._high = torch.tensor([DOMAIN[0][1], DOMAIN[1][1]], dtype=dtype, device=self.device)

    @classmethod
    def _box(cls, name: str, value, owner: str) -> tuple[tuple[float, float], tuple[float, float]]:
        try:
            x_range, y_range = value
        except (TypeError, ValueError):
            raise ValueError(f"{owner}: {name} must be ((x_low, x_high), (y_low, y_high)), got {value!r}") from None
        box = (cls._range(f"{name}[x]", x_range, owner), cls._range(f"{name}[y]", y_range, owner))
        for (low, high), (d_low, d_high), axis in zip(box, DOMAIN, "xy", strict=True):
            if low < d_low or high > d_high:
                raise ValueError(f"{owner}: {name}[{axis}]=({low}, {high}) leaves the domain [{d_low}, {d_high}]")
        return box

    @property
    def state(self) -> torch.Tensor:
        """Particle positions, ``(*batch_size, 2)``."""
        return self._p.reshape(*self.batch_size, 2).clone()

    def _sample_params(self, n: int) -> torch.Tensor:
        (tx, ty) = self.target_range
        return torch.stack(
            (
                self._uniform(n, tx),
                self._uniform(n, ty),
                self._uniform(n, self.A_range),
                self._uniform(n, self.omega_range),
            ),
            dim=-1,
        )

    def _random_starts(self, n: int) -> torch.Tensor:
        sx, sy = self.start_range
        return torch.stack((self._uniform(n, sx), self._uniform(n, sy)), dim=-1)

    def _reset_rows(self, rows: torch.Tensor, state: torch.Tensor | None) -> None:
        if state is None:
            state = self._random_starts(rows.numel())
        self._p[rows] = torch.minimum(torch.maximum(state, self._low), self._high)

    def _shared_states(self, params: torch.Tensor, cells: int, episodes: int) -> torch.Tensor:
        return self._random_starts(episodes).expand(cells, episodes, 2).reshape(cells * episodes, 2)

    def observe(self, state: torch.Tensor, step_count: torch.Tensor | int, params: torch.Tensor) -> torch.Tensor:
        """``[x, y, k / max_steps]``: the position and the elapsed fraction of the episode, then with
        ``observe_phase`` ``[sin(omega t), cos(omega t)]``.

        Example:
            >>> import torch
            >>> from hyperrl.envs import GyreEnv
            >>> env = GyreEnv(observe_phase=True)
            >>> env.observe(torch.tensor([0.5, 0.5]), 0, torch.tensor([1.0, 0.5, 0.1, 0.7]))
            tensor([0.5000, 0.5000, 0.0000, 0.0000, 1.0000])
        """
        step = torch.as_tensor(step_count, device=state.device).to(state.dtype).expand(state.shape[:-1])
        observation = [state, (step / self.max_steps)[..., None]]
        if self.observe_phase:
            phase = params[..., 3] * step * self.dt
            observation += [torch.sin(phase)[..., None], torch.cos(phase)[..., None]]
        return torch.cat(observation, dim=-1)

    def _observe(self) -> torch.Tensor:
        return self.observe(self._p, self._step_count, self._params).reshape(*self.batch_size, self.obs_dim)

    def transition(
        self, state: torch.Tensor, step_count: torch.Tensor | int, action: torch.Tensor, params: torch.Tensor
    ) -> Transition:
        """One RK4 step of the particle at the time ``step_count * dt``, clamped to the domain (the env's step).

        The costs are those of the position before the step; the episode terminates when the new position is
        within ``sqrt(goal_tolerance)`` of the target. Tensors of another float dtype than the env's are
        computed in theirs (the constants are Python floats and the domain's bounds are exact).

        Example:
            >>> import torch
            >>> from hyperrl.envs import GyreEnv
            >>> env = GyreEnv(batch_size=[3], seed=0)
            >>> td = env.reset()
            >>> out = env.transition(env.state[:, None], 0, torch.zeros(3, 16, 2), td["params"][:, None])
            >>> out.next_state.shape, out.reward.shape   # 16 candidate actions per instance
            (torch.Size([3, 16, 2]), torch.Size([3, 16]))
        """
        target, A, omega = params[..., :2], params[..., 2], params[..., 3]
        state_cost = torch.sum((state - target) ** 2, dim=-1)
        action_cost = self.alpha * torch.sum(action**2, dim=-1)
        # The time as a float of the state's dtype times dt, whatever the caller's step type: the flow mixes,
        # so even a last-bit difference in t makes trajectories drift apart.
        t = torch.as_tensor(step_count, device=state.device).to(state.dtype) * self.dt
        p_next = gyre_step(state, t, self.speed * action, A, self.eps, omega, self.dt)
        p_next = torch.minimum(torch.maximum(p_next, self._low), self._high)
        terminated = torch.sum((p_next - target) ** 2, dim=-1) < self.goal_tolerance
        return Transition.of(p_next, state_cost, action_cost, terminated)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.transition(self._p, self._step_count, self._action(tensordict), self._params)
        self._p = out.next_state
        self._step_count += 1
        truncated = self._step_count >= self.max_steps
        return self._pack_step(out.state_cost, out.action_cost, out.terminated, truncated)

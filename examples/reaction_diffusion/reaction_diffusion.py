"""A linear reaction–advection–diffusion equation on a periodic domain, as a HypeRL system.

``y_t = D y_xx - c y_x + lam y + sum_i a_i psi_i(x)`` on ``[0, L)``, periodic, with mu = ``(lam, c)``: the
reaction rate and the advection speed. Written as a user of HypeRL would write their own system: a
:class:`hyperrl.envs.ParametricEnv` subclass in its own module, outside the library, named in an env yaml by
its import path (``system: reaction_diffusion.ReactionDiffusionEnv`` with this folder on ``PYTHONPATH``).

The state is the solution at ``n_points`` grid points; second-order central differences give the linear ODE
``dy/dt = A(mu) y + B a`` (:func:`rd_operator`, :func:`gaussian_actuators`). A zero-order hold of the action
over the control interval ``dt`` is integrated exactly through the matrix exponential of the augmented matrix
``[[A, B], [0, 0]] dt`` (:func:`zero_order_hold`), so the discrete-time linear model ``y' = A_d y + B_d a``
*is* the env, and the discrete LQR of ``lqr.py`` is its exact optimum. That step is written once, as the
class's pure :meth:`~ReactionDiffusionEnv.transition`, which the env's step calls and through which
``python -m hyperrl.control`` plans (MPC). Mode ``k`` (wavenumber
``2 pi k / L``) grows at ``lam - D k^2`` (up to the discretisation): with the defaults (``L = 2 pi``,
``D = 0.1``) the longest waves are unstable for every ``lam > 0.1``, and ``k = 2`` too for ``lam > 0.4``.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase

from hyperrl.envs import ParametricEnv
from hyperrl.envs.base import Transition

__all__ = ["ReactionDiffusionEnv", "rd_operator", "gaussian_actuators", "zero_order_hold"]


def rd_operator(lam: torch.Tensor, c: torch.Tensor, *, n_points: int, length: float, diffusion: float) -> torch.Tensor:
    """The semi-discrete operator ``A(mu) = D d_xx - c d_x + lam`` ``(*batch, n, n)`` (periodic central differences).

    Example:
        >>> A = rd_operator(torch.tensor([0.3]), torch.tensor([0.5]), n_points=8, length=2 * math.pi, diffusion=0.1)
        >>> A.shape, bool(torch.allclose(A.sum(-1), torch.full((1, 8), 0.3, dtype=A.dtype)))
        (torch.Size([1, 8, 8]), True)
    """
    h = length / n_points
    eye = torch.eye(n_points, dtype=torch.float64, device=lam.device)
    right, left = torch.roll(eye, 1, dims=1), torch.roll(eye, -1, dims=1)  # (right @ y)_j = y_{j+1}
    laplacian = (right - 2 * eye + left) / h**2
    gradient = (right - left) / (2 * h)
    lam, c = lam.double()[..., None, None], c.double()[..., None, None]
    return diffusion * laplacian - c * gradient + lam * eye


def gaussian_actuators(n_points: int, length: float, n_actuators: int, width: float) -> torch.Tensor:
    """``psi_i(x_j) = exp(-(d(x_j, m_i) / width)^2)`` ``(n_actuators, n_points)``, centres ``(i + 1/2) L / m``.

    ``d`` is the periodic distance, as for the KS actuators of :class:`hyperrl.dynamics.KSSolver`.

    Example:
        >>> gaussian_actuators(16, 2 * math.pi, 4, 0.4).shape
        torch.Size([4, 16])
    """
    x = torch.arange(n_points, dtype=torch.float64) * length / n_points
    centres = (torch.arange(n_actuators, dtype=torch.float64) + 0.5) * length / n_actuators
    gap = torch.remainder(x[None, :] - centres[:, None] + length / 2, length) - length / 2
    return torch.exp(-((gap / width) ** 2))


def zero_order_hold(A: torch.Tensor, B: torch.Tensor, dt: float) -> tuple[torch.Tensor, torch.Tensor]:
    """Exact discretisation of ``dy/dt = A y + B a`` with ``a`` held over ``dt``: ``(A_d, B_d)``.

    ``expm([[A, B], [0, 0]] dt) = [[A_d, B_d], [0, I]]`` with ``A_d = e^{A dt}``, ``B_d = int_0^dt e^{A s} ds B``;
    batched over the leading dimensions of ``A`` (``B`` broadcasts).

    Example:
        >>> A, B = torch.tensor([[[-1.0]]], dtype=torch.float64), torch.tensor([[1.0]], dtype=torch.float64)
        >>> A_d, B_d = zero_order_hold(A, B, 1.0)
        >>> round(float(A_d), 6), round(float(B_d), 6)  # e^-1 and 1 - e^-1
        (0.367879, 0.632121)
    """
    n, m = A.shape[-1], B.shape[-1]
    B = B.to(A.dtype).expand(*A.shape[:-2], n, m)
    top = torch.cat((A, B), dim=-1)
    augmented = torch.cat((top, torch.zeros(*A.shape[:-2], m, n + m, dtype=A.dtype, device=A.device)), dim=-2)
    M = torch.linalg.matrix_exp(augmented * dt)
    return M[..., :n, :n], M[..., :n, n:]


class ReactionDiffusionEnv(ParametricEnv):
    """Stabilise ``y_t = D y_xx - c y_x + lam y + sum_i a_i psi_i(x)`` (periodic) with Gaussian actuators.

    Each episode draws ``mu = (lam, c)`` uniformly from ``lam_range`` x ``c_range`` and a random smooth
    initial state (the ``n_init_modes`` longest waves, coefficients ``N(0, 1) / k`` times ``init_amplitude``),
    then lasts ``max_steps`` control steps of ``dt``. The action ``a`` in ``[-1, 1]^n_actuators`` scales the
    actuators ``actuator_gain psi_i``. The reward of a step is ``-(h sum_j y_j^2 + alpha sum_i a_i^2)`` on the
    state *before* the action (``h sum_j y_j^2`` is ``int y^2 dx`` on the grid, exact for the trigonometric
    polynomials the grid resolves): ``state_cost`` and ``action_cost``. The observation is the full state
    and the fraction of the episode elapsed, ``[y_1..y_n, k / max_steps]``, so that the finite-horizon
    optimum (time-varying gains) is a function of what the agent observes.

    ``reset(td)`` takes ``td["params"]`` ``(*batch, 2)`` and, when given, the initial state ``td["state"]``
    ``(*batch, n_points)``. The state is linear in the initial state and actions and cannot leave the floats
    within an episode at these rates (growth ``e^{(lam - D) T}``), so no divergence guard is needed.

    Example:
        >>> from reaction_diffusion import ReactionDiffusionEnv
        >>> env = ReactionDiffusionEnv(batch_size=[4], seed=0)
        >>> td = env.rollout(3)
        >>> td["next", "observation"].shape, td["params"].shape
        (torch.Size([4, 3, 17]), torch.Size([4, 3, 2]))
    """

    param_names = ("lam", "c")
    params_dim = 2
    physical_params = ("lam", "c")
    # The default generalization map: wider than the training ranges, to see extrapolation.
    map_axes = (("lam", 0.0, 0.8), ("c", -0.5, 1.5))
    map_episodes_per_cell = 16
    # SHAC's window: the gradient grows faster than h^2 from 32 steps on (the unstable modes compound; see
    # docs/results/cpu-quick/shac/gradient-health/).
    shac_window = 16

    def __init__(
        self,
        *,
        lam_range: tuple[float, float] = (0.2, 0.6),
        c_range: tuple[float, float] = (0.0, 1.0),
        diffusion: float = 0.1,
        length: float = 2 * math.pi,
        n_points: int = 16,
        n_actuators: int = 4,
        actuator_width: float = 0.5,
        actuator_gain: float = 3.0,
        dt: float = 0.1,
        max_steps: int = 50,
        alpha: float = 1.0,
        init_amplitude: float = 0.2,
        n_init_modes: int = 3,
        batch_size: torch.Size | list[int] | int | None = None,
        device: torch.device | str | None = "cpu",
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        name = type(self).__name__
        self.lam_range = self._range("lam_range", lam_range, name)
        self.c_range = self._range("c_range", c_range, name)
        for key, value in (("length", length), ("dt", dt), ("actuator_width", actuator_width)):
            if not (value > 0 and math.isfinite(value)):
                raise ValueError(f"{name}: {key} must be a positive number, got {value}")
        for key, value in (("diffusion", diffusion), ("alpha", alpha), ("init_amplitude", init_amplitude)):
            if not (value >= 0 and math.isfinite(value)):
                raise ValueError(f"{name}: {key} must be a non-negative number, got {value}")
        for key, value, low in (
            ("n_points", n_points, 4),
            ("n_actuators", n_actuators, 1),
            ("max_steps", max_steps, 1),
            ("n_init_modes", n_init_modes, 1),
        ):
            if not (isinstance(value, int) and value >= low):
                raise ValueError(f"{name}: {key} must be an integer >= {low}, got {value}")
        if n_init_modes > n_points // 2:
            raise ValueError(f"{name}: n_init_modes={n_init_modes} exceeds the grid's n_points // 2 = {n_points // 2}")
        if not math.isfinite(actuator_gain):
            raise ValueError(f"{name}: actuator_gain must be finite, got {actuator_gain}")
        self.diffusion, self.length, self.dt = float(diffusion), float(length), float(dt)
        self.n_points, self.max_steps = n_points, max_steps
        self.alpha, self.init_amplitude, self.n_init_modes = float(alpha), float(init_amplitude), n_init_modes
        self.grid_spacing = self.length / n_points
        self.obs_dim = n_points + 1
        self.state_dim = n_points
        self.action_dim = n_actuators
        super().__init__(batch_size=batch_size, device=device, seed=seed, dtype=dtype)
        #: ``B`` of the semi-discrete ODE, ``(n_points, n_actuators)``, float64.
        self.input_matrix = (actuator_gain * gaussian_actuators(n_points, length, n_actuators, actuator_width)).T.to(
            self.device
        )
        self.x = torch.arange(n_points, dtype=torch.float64, device=self.device) * self.grid_spacing
        self._y = torch.zeros(self.n_envs, n_points, dtype=dtype, device=self.device)
        self._A_d = torch.zeros(self.n_envs, n_points, n_points, dtype=dtype, device=self.device)
        self._B_d = torch.zeros(self.n_envs, n_points, n_actuators, dtype=dtype, device=self.device)
        self._last_matrices: tuple[torch.Tensor, torch.Tensor, torch.Tensor] | None = None

    # ------------------------------------------------------------------ the model (also what lqr.py uses)
    def continuous_model(self, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(A(mu), B)`` of the semi-discrete ODE for ``params`` ``(*batch, 2)``, float64."""
        params = torch.as_tensor(params, device=self.device)
        A = rd_operator(
            params[..., 0], params[..., 1], n_points=self.n_points, length=self.length, diffusion=self.diffusion
        )
        return A, self.input_matrix

    def discrete_model(self, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(A_d, B_d)`` of one control step for ``params`` ``(*batch, 2)``, float64: the env steps with these."""
        A, B = self.continuous_model(params)
        return zero_order_hold(A, B, self.dt)

    def step_matrices(self, params: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``(A_d, B_d)`` of :meth:`discrete_model` in the env's dtype, for the transition.

        The env's own parameters get the matrices the env computed when their episodes started (the running
        episodes' step); other parameters are computed, and the last ones kept, so a planner stepping one
        horizon pays for one matrix exponential. Parameters that require a gradient are always computed
        (differentiably: the fit of mu through the physics).
        """
        if params.requires_grad:
            A_d, B_d = self.discrete_model(params)
            return A_d.to(self.dtype), B_d.to(self.dtype)
        if _same(params, self._params):
            return self._A_d, self._B_d
        if self._last_matrices is None or not _same(params, self._last_matrices[0]):
            A_d, B_d = self.discrete_model(params)
            self._last_matrices = (params.clone(), A_d.to(self.dtype), B_d.to(self.dtype))
        return self._last_matrices[1], self._last_matrices[2]

    def transition(
        self, state: torch.Tensor, step_count: torch.Tensor | int, action: torch.Tensor, params: torch.Tensor
    ) -> Transition:
        """``y' = A_d(mu) y + B_d a``, costed on the state before the step (the env's step); no termination.

        ``state`` ``(*lead, n_points)``, ``action`` ``(*lead, n_actuators)`` and ``params`` ``(*lead, 2)``
        broadcast; the step is time-invariant, so ``step_count`` is not used. Computed in the env's dtype.

        Example:
            >>> from reaction_diffusion import ReactionDiffusionEnv
            >>> env = ReactionDiffusionEnv(batch_size=[3], seed=0)
            >>> td = env.reset()
            >>> out = env.transition(env.state[:, None], 0, torch.zeros(3, 8, 4), td["params"][:, None])
            >>> out.next_state.shape, out.reward.shape   # 8 candidate actions per instance
            (torch.Size([3, 8, 16]), torch.Size([3, 8]))
        """
        A_d, B_d = self.step_matrices(params)
        state_cost = self.grid_spacing * torch.sum(state**2, dim=-1)
        action_cost = self.alpha * torch.sum(action**2, dim=-1)
        next_state = (A_d @ state[..., None] + B_d @ action[..., None]).squeeze(-1)
        return Transition.of(next_state, state_cost, action_cost)

    @property
    def state_weight(self) -> float:
        """``Q = state_weight * I``: the state cost ``h sum_j y_j^2`` of a step."""
        return self.grid_spacing

    @property
    def state(self) -> torch.Tensor:
        """The solution on the grid, ``(*batch_size, n_points)``."""
        return self._y.reshape(*self.batch_size, self.state_dim).clone()

    # ------------------------------------------------------------------ the ParametricEnv contract
    def _sample_params(self, n: int) -> torch.Tensor:
        return torch.stack((self._uniform(n, self.lam_range), self._uniform(n, self.c_range)), dim=-1)

    def _random_smooth_state(self, n: int) -> torch.Tensor:
        modes = torch.arange(1, self.n_init_modes + 1, device=self.device, dtype=self.dtype)
        phase = 2 * math.pi * modes[:, None] * self.x.to(self.dtype)[None, :] / self.length
        coeffs = torch.randn(n, 2, self.n_init_modes, generator=self._rng, device=self.device, dtype=self.dtype)
        coeffs = coeffs / modes
        return self.init_amplitude * (coeffs[:, 0] @ torch.cos(phase) + coeffs[:, 1] @ torch.sin(phase))

    def _reset_rows(self, rows: torch.Tensor, state: torch.Tensor | None) -> None:
        A_d, B_d = self.discrete_model(self._params[rows])
        self._A_d[rows], self._B_d[rows] = A_d.to(self.dtype), B_d.to(self.dtype)
        self._y[rows] = self._random_smooth_state(rows.numel()) if state is None else state

    def _shared_states(self, params: torch.Tensor, cells: int, episodes: int) -> torch.Tensor:
        y0 = self._random_smooth_state(episodes).expand(cells, episodes, self.state_dim)
        return y0.reshape(cells * episodes, self.state_dim)

    def observe(self, state: torch.Tensor, step_count: torch.Tensor | int, params: torch.Tensor) -> torch.Tensor:
        """``[y, k / max_steps]``: the solution on the grid and the elapsed fraction of the episode."""
        step = torch.as_tensor(step_count, device=state.device).to(state.dtype).expand(state.shape[:-1])
        return torch.cat((state, (step / self.max_steps)[..., None]), dim=-1)

    def _observe(self) -> torch.Tensor:
        return self.observe(self._y, self._step_count, self._params).reshape(*self.batch_size, self.obs_dim)

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        out = self.transition(self._y, self._step_count, self._action(tensordict), self._params)
        self._y = out.next_state
        self._step_count += 1
        truncated = self._step_count >= self.max_steps
        return self._pack_step(out.state_cost, out.action_cost, out.terminated, truncated)


def _same(a: torch.Tensor, b: torch.Tensor) -> bool:
    return a.shape == b.shape and a.dtype == b.dtype and a.device == b.device and torch.equal(a, b)

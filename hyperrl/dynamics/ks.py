"""Forced, controlled Kuramoto–Sivashinsky equation with a Fourier pseudo-spectral ETDRK4 solver.

    s_t + s s_x + s_xx + s_xxxx + nu cos(4 pi x / L) = sum_i a_i psi_i(x),   x in [0, L) periodic.

Pure torch: no RL in this module. Every function is batched over leading dimensions.
"""

from __future__ import annotations

import math

import torch

from hyperrl.common.checks import resolve_device

__all__ = ["KSSolver"]


class KSSolver:
    """ETDRK4 (Cox–Matthews) integrator with Kassam–Trefethen contour-integral coefficients.

    The linear part ``k^2 - k^4`` is integrated exactly; the nonlinear term ``-(s^2)_x / 2`` and the
    forcing ``f = sum_i a_i psi_i - nu cos(4 pi x / L)`` (held constant over one step) enter the
    fourth-order exponential Runge–Kutta stages. Coefficients are computed once, in float64, and
    stored in ``dtype``; the solver then works in that dtype on ``device``.

    Args:
        length: domain length L.
        n_points: number of grid points N (even).
        dt: time step of :meth:`step`.
        n_actuators: number of Gaussian actuators, centred at ``(i + 1/2) L / n_actuators``.
        actuator_width: width sigma of ``psi_i(x) = 0.5 exp(-(d(x, m_i) / sigma)^2)``.
        dtype: ``torch.float32`` (fast, for RL) or ``torch.float64`` (for accuracy work).
        device: torch device.

    Example:
        >>> import torch
        >>> from hyperrl.dynamics import KSSolver
        >>> solver = KSSolver(dtype=torch.float64)
        >>> y0 = torch.cos(2 * torch.pi * solver.x / solver.length).expand(4, -1)
        >>> y1 = solver.step(y0, torch.zeros(4, 8, dtype=torch.float64), nu=0.1)
        >>> y1.shape
        torch.Size([4, 64])
    """

    def __init__(
        self,
        length: float = 22.0,
        n_points: int = 64,
        dt: float = 0.1,
        n_actuators: int = 8,
        actuator_width: float = 0.8,
        dtype: torch.dtype = torch.float32,
        device: torch.device | str = "cpu",
        contour_points: int = 32,
    ) -> None:
        if not (length > 0):
            raise ValueError(f"KSSolver: length must be positive, got {length}")
        if not (dt > 0) or not math.isfinite(dt):
            raise ValueError(f"KSSolver: dt must be a positive finite number, got {dt}")
        if n_points < 4 or n_points % 2:
            raise ValueError(f"KSSolver: n_points must be an even integer >= 4, got {n_points}")
        if n_actuators < 1:
            raise ValueError(f"KSSolver: n_actuators must be >= 1, got {n_actuators}")
        if not (actuator_width > 0):
            raise ValueError(f"KSSolver: actuator_width must be positive, got {actuator_width}")
        if dtype not in (torch.float32, torch.float64):
            raise ValueError(f"KSSolver: dtype must be torch.float32 or torch.float64, got {dtype}")
        self.length = float(length)
        self.n_points = int(n_points)
        self.dt = float(dt)
        self.n_actuators = int(n_actuators)
        self.actuator_width = float(actuator_width)
        self.dtype = dtype
        self.device = resolve_device(device)

        f64 = dict(dtype=torch.float64, device=self.device)
        x = self.length * torch.arange(self.n_points, **f64) / self.n_points
        centres = (torch.arange(self.n_actuators, **f64) + 0.5) * self.length / self.n_actuators
        dist = torch.remainder(x[None, :] - centres[:, None], self.length)
        dist = torch.minimum(dist, self.length - dist)  # periodic distance
        actuators = 0.5 * torch.exp(-((dist / self.actuator_width) ** 2))
        # Tails below 1e-30 would be float32 denormals, which slow every product with them on CPU.
        actuators = torch.where(actuators < 1e-30, torch.zeros_like(actuators), actuators)
        nu_shape = torch.cos(4 * math.pi * x / self.length)

        k = 2 * math.pi / self.length * torch.arange(self.n_points // 2 + 1, **f64)
        lin = k**2 - k**4
        # The Nyquist mode of a real signal has no well-defined odd derivative: drop it.
        k_deriv = k.clone()
        k_deriv[-1] = 0.0
        coeffs = _etdrk4_coefficients(lin, self.dt, contour_points)

        cdtype = torch.complex64 if dtype == torch.float32 else torch.complex128
        self.x = x.to(dtype)
        self.actuators = actuators.to(dtype)
        self.nu_profile = nu_shape.to(dtype)
        self.wavenumbers = k.to(dtype)
        self.linear_rates = lin.to(dtype)
        # The stages below fold the nonlinear factor G = -ik/2 into the ETDRK4 weights once, so that a
        # step is 8 FFTs and a few dozen fused multiply-adds (+15-25% env-steps/s over the textbook form).
        E, E2, Q, f1, f2, f3 = coeffs
        G = -0.5j * k_deriv
        self._E, self._E2 = E.to(cdtype), E2.to(cdtype)
        self._QG, self._f1G, self._f2G2, self._f3G = ((c * G).to(cdtype) for c in (Q, f1, 2 * f2, f3))
        self._negQG = -self._QG
        self._k_shift = k_deriv.to(dtype)
        no_mean = torch.ones_like(k)
        no_mean[0] = 0.0
        self._no_mean = no_mean.to(cdtype)
        # The forcing enters the stages only through five weighted spectra of its zero-mean part; they are
        # linear in (actions, nu), so one complex matmul per call gives all five (no FFT of the forcing).
        weights = torch.stack((Q, -Q, f1, 4 * f2, f3))[:, None, :] * no_mean  # (5, 1, K)
        actuator_hat = torch.fft.rfft(actuators, dim=-1)  # (n_actuators, K)
        nu_hat = torch.fft.rfft(nu_shape, dim=-1)
        # Stored as real (re, im) pairs: a real matmul is far faster on CPU than complex arithmetic.
        forcing_weights = (weights * actuator_hat).permute(1, 0, 2)  # (n_actuators, 5, K)
        self._forcing_weights = torch.view_as_real(forcing_weights).reshape(self.n_actuators, -1).to(dtype)
        self._nu_weights = torch.view_as_real(weights[:, 0, :] * nu_hat).reshape(-1).to(dtype)
        self._actuator_means = actuators.mean(dim=-1).to(dtype)  # d mean / dt per unit action

    # ------------------------------------------------------------------ helpers
    def _check_inputs(self, actions: torch.Tensor, nu: torch.Tensor | float) -> tuple[torch.Tensor, torch.Tensor]:
        if actions.shape[-1] != self.n_actuators:
            raise ValueError(
                f"KSSolver: actions must have last dimension {self.n_actuators}, got shape {tuple(actions.shape)}"
            )
        return actions.to(self.dtype), torch.as_tensor(nu, dtype=self.dtype, device=self.device)

    def forcing(self, actions: torch.Tensor, nu: torch.Tensor | float) -> torch.Tensor:
        """Physical-space forcing ``sum_i a_i psi_i(x) - nu cos(4 pi x / L)``, shape ``(..., N)``."""
        actions, nu = self._check_inputs(actions, nu)
        return actions @ self.actuators - nu[..., None] * self.nu_profile

    def to_spectral(self, y: torch.Tensor) -> torch.Tensor:
        return torch.fft.rfft(y, dim=-1)

    def to_physical(self, v: torch.Tensor) -> torch.Tensor:
        return torch.fft.irfft(v, n=self.n_points, dim=-1)

    def _check_state(self, y: torch.Tensor) -> None:
        if y.shape[-1] != self.n_points:
            raise ValueError(f"KSSolver: state must have last dimension {self.n_points}, got shape {tuple(y.shape)}")

    def _square_hat(self, v: torch.Tensor) -> torch.Tensor:
        u = torch.fft.irfft(v, n=self.n_points, dim=-1)
        return torch.fft.rfft(u * u, dim=-1)

    def _phases(self, shifts: torch.Tensor) -> torch.Tensor:
        """``exp(i k X)`` for translations ``X`` (``(m, ...)``): the Fourier factors of a shift by ``X``.

        ``complex(cos, sin)`` in one call for all shifts: 4x faster on CPU than ``torch.polar``.
        """
        angle = shifts[..., None] * self._k_shift
        return torch.complex(torch.cos(angle), torch.sin(angle))

    def _step_spectral(
        self, w: torch.Tensor, p_mid: torch.Tensor, p_end: torch.Tensor, forcing: tuple[torch.Tensor, ...]
    ) -> torch.Tensor:
        """One Cox–Matthews ETDRK4 step of the zero-mean part ``w`` in the frame moving with the mean.

        The spatial mean obeys ``d mean/dt = mean(f)`` exactly (the nonlinear term has zero mean), and
        the zero-mean part ``w`` (``w[..., 0] = 0``) is advected by it. In the frame
        ``x' = x - X(t)``, ``X = mean0 t + mean(f) t^2 / 2``, that advection disappears and the forcing
        turns into ``exp(i k X(t)) F``, evaluated at each stage's time (``p_mid``, ``p_end``). Without
        this, ETDRK4 at dt = 0.1 goes unstable once |mean| exceeds about 15 (a policy saturating the
        actuators gets there), while the physical solution is merely translated (Galilean invariance).
        """
        QF, negQF, f1F, f2x4F, f3F = forcing
        QF_mid = p_mid * QF
        w0 = self._square_hat(w)
        a = torch.addcmul(torch.addcmul(QF, self._E2, w), self._QG, w0)
        wa = self._square_hat(a)
        b = torch.addcmul(torch.addcmul(QF_mid, self._E2, w), self._QG, wa)
        wb = self._square_hat(b)
        c = torch.addcmul(torch.add(negQF, QF_mid, alpha=2), self._E2, a)  # E2 a + Q (2 F_mid - F)
        c = torch.addcmul(c, self._negQG, torch.add(w0, wb, alpha=-2))  # + QG (2 wb - w0)
        wc = self._square_hat(c)
        out = torch.addcmul(f1F, self._E, w)
        out = torch.addcmul(out, p_mid, f2x4F)
        out = torch.addcmul(out, p_end, f3F)
        out = torch.addcmul(out, self._f1G, w0)
        out = torch.addcmul(out, self._f2G2, wa + wb)
        out = torch.addcmul(out, self._f3G, wc)
        return out * p_end.conj()  # back to the fixed frame

    # ------------------------------------------------------------------ public API
    def step(self, y0: torch.Tensor, actions: torch.Tensor, nu: torch.Tensor | float) -> torch.Tensor:
        """Advance the state ``y0`` (..., N) by one ``dt`` with ``actions`` (..., n_actuators) and ``nu``."""
        return self.advance(y0, actions, nu, n_steps=1)

    def advance(self, y0: torch.Tensor, actions: torch.Tensor, nu: torch.Tensor | float, n_steps: int) -> torch.Tensor:
        """Advance ``n_steps`` steps of ``dt`` with the forcing held constant, staying in Fourier space."""
        self._check_state(y0)
        actions, nu = self._check_inputs(actions, nu)
        K = self.n_points // 2 + 1
        weighted = torch.addcmul(actions @ self._forcing_weights, nu[..., None], self._nu_weights, value=-1)
        forcing = torch.view_as_complex(weighted.unflatten(-1, (5, K, 2))).unbind(-2)  # QF, -QF, f1F, 4f2F, f3F
        mean_rate = actions @ self._actuator_means
        v = torch.fft.rfft(y0.to(self.dtype), dim=-1)
        mean = v[..., 0].real / self.n_points
        w = v * self._no_mean
        # Shifts of each step's frame at its mid and end points, for all steps at once.
        h, n = self.dt, int(n_steps)
        step_start = h * torch.arange(n, dtype=self.dtype, device=self.device).reshape((n,) + (1,) * mean.dim())
        step_means = mean + mean_rate * step_start
        shifts = torch.stack((step_means * (h / 2) + mean_rate * (h * h / 8), step_means * h + mean_rate * (h * h / 2)))
        phases = self._phases(shifts)  # (2, n, ..., K)
        for j in range(n):
            w = self._step_spectral(w, phases[0, j], phases[1, j], forcing)
        return torch.fft.irfft(w, n=self.n_points, dim=-1) + (mean + mean_rate * (h * n))[..., None]


def _etdrk4_coefficients(lin: torch.Tensor, dt: float, contour_points: int) -> tuple[torch.Tensor, ...]:
    """Kassam & Trefethen (2005): evaluate the phi-functions by a mean over a circle in the complex plane.

    A direct evaluation of e.g. ``(e^z - 1) / z`` cancels catastrophically for small ``|z|``; the
    contour average around each ``z = dt * lin`` is accurate to machine precision for all modes.
    """
    hl = dt * lin
    roots = torch.exp(1j * math.pi * (torch.arange(1, contour_points + 1, dtype=torch.float64) - 0.5) / contour_points)
    lr = hl[:, None].to(torch.complex128) + roots.to(lin.device)[None, :]
    e_lr = torch.exp(lr)
    Q = dt * torch.real(torch.mean((torch.exp(lr / 2) - 1) / lr, dim=1))
    f1 = dt * torch.real(torch.mean((-4 - lr + e_lr * (4 - 3 * lr + lr**2)) / lr**3, dim=1))
    f2 = dt * torch.real(torch.mean((2 + lr + e_lr * (-2 + lr)) / lr**3, dim=1))
    f3 = dt * torch.real(torch.mean((-4 - 3 * lr - lr**2 + e_lr * (4 - lr)) / lr**3, dim=1))
    return torch.exp(hl), torch.exp(hl / 2), Q, f1, f2, f3

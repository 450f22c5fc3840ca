"""Single-environment numpy versions of the paper's KS and double-gyre environments (the reference scheme).

The paper's public code (numpy/gym) steps one environment at a time on the CPU. This module is an
independent re-implementation of that *scheme*, written for the throughput comparison in
``benchmarks/envs.py``; it does the same work per step as :class:`hyperrl.envs.KSEnv` /
:class:`hyperrl.envs.GyreEnv` but one environment at a time:

- KS: the forced equation ``s_t + s s_x + s_xx + s_xxxx + nu cos(4 pi x / L) = sum_i a_i psi_i(x)``
  on ``L = 22``, ``N = 64``, integrated like the reference code with CNAB2 (Crank–Nicolson for the
  linear part ``k^2 - k^4``, Adams–Bashforth 2 for ``-0.5 i k FFT(s^2)`` plus the forcing) with 15
  substeps per ``dt = 0.1`` (``numpy.fft.rfft``), each action held for ``frame_skip = 2`` solver steps.
- Gyre: the double gyre (SPEC section 4) with RK4, one particle, control velocity ``0.2 a``.

It is deliberately a *fair* reference: vectorised actuator kernels, real FFTs and no history
bookkeeping, so it is faster per step than the paper's code (which builds the kernels with a Python
double loop and converts its growing trajectory list to an array every step).

Run ``python benchmarks/reference_numpy.py --check`` to compare both against ``hyperrl.dynamics``.
"""

from __future__ import annotations

import argparse
import math
import sys

import numpy as np

__all__ = ["NumpyKSSolver", "NumpyKSEnv", "NumpyGyreEnv", "gyre_rk4_step", "run_checks"]


class NumpyKSSolver:
    """CNAB2 pseudo-spectral solver of the forced KS equation, one state ``(N,)`` at a time.

    Per substep ``h = dt / substeps``, in Fourier space with ``L_k = k^2 - k^4``::

        v_{n+1} = [(1 + h L / 2) v_n + h (3/2 N_n - 1/2 N_{n-1})] / (1 - h L / 2),
        N(v) = -0.5 i k FFT(s^2) + FFT(f),   f = sum_i a_i psi_i - nu cos(4 pi x / L).

    As in the reference code, every call of :meth:`step` restarts the multistep scheme with
    ``N_{-1} = N_0``. The Nyquist mode's odd derivative is dropped (as ``hyperrl``'s solver does).
    """

    def __init__(
        self,
        length: float = 22.0,
        n_points: int = 64,
        dt: float = 0.1,
        n_actuators: int = 8,
        actuator_width: float = 0.8,
        substeps: int = 15,
    ) -> None:
        self.length = float(length)
        self.n_points = int(n_points)
        self.dt = float(dt)
        self.n_actuators = int(n_actuators)
        self.substeps = int(substeps)
        self.x = self.length * np.arange(self.n_points) / self.n_points
        centres = (np.arange(self.n_actuators) + 0.5) * self.length / self.n_actuators
        dist = np.remainder(self.x[None, :] - centres[:, None], self.length)
        dist = np.minimum(dist, self.length - dist)
        self.actuators = 0.5 * np.exp(-((dist / actuator_width) ** 2))  # (n_actuators, N)
        self.nu_profile = np.cos(4 * math.pi * self.x / self.length)

        k = 2 * math.pi / self.length * np.arange(self.n_points // 2 + 1)
        lin = k**2 - k**4
        k_deriv = k.copy()
        k_deriv[-1] = 0.0
        h = self.dt / self.substeps
        self._h = h
        self._g = -0.5j * k_deriv
        self._a_inv = 1.0 / (1.0 - 0.5 * h * lin)
        self._b = 1.0 + 0.5 * h * lin

    def forcing(self, action: np.ndarray, nu: float) -> np.ndarray:
        """Physical-space forcing ``sum_i a_i psi_i(x) - nu cos(4 pi x / L)``, shape ``(N,)``."""
        return action @ self.actuators - nu * self.nu_profile

    def step(self, y: np.ndarray, action: np.ndarray, nu: float, n_steps: int = 1) -> np.ndarray:
        """Advance the state ``y`` by ``n_steps`` solver steps of ``dt`` with the forcing held constant."""
        rfft, irfft, n = np.fft.rfft, np.fft.irfft, self.n_points
        g, a_inv, b, h = self._g, self._a_inv, self._b, self._h
        forcing_hat = rfft(self.forcing(action, nu))
        v = rfft(y)
        last = self.substeps - 1
        for _ in range(n_steps):
            nonlin = g * rfft(y * y) + forcing_hat
            prev = nonlin
            for i in range(self.substeps):
                v = a_inv * (b * v + h * (1.5 * nonlin - 0.5 * prev))
                y = irfft(v, n)
                if i < last:
                    prev = nonlin
                    nonlin = g * rfft(y * y) + forcing_hat
        return y


class NumpyKSEnv:
    """One KS control environment: 8 sensors, reward on the state before the action, frame skip 2.

    ``reset`` draws ``y_ref ~ U(y_ref_range)``, ``nu ~ U(nu_range)`` and a small random smooth state,
    then runs ``burn_in`` time units uncontrolled. ``step(action)`` returns ``(obs, reward, done)``
    with ``reward = -mean((y - y_ref)^2) - alpha mean(a^2)``.
    """

    def __init__(
        self,
        nu_range: tuple[float, float] = (0.0, 0.0),
        y_ref_range: tuple[float, float] = (-3.0, 3.0),
        n_sensors: int = 8,
        frame_skip: int = 2,
        max_steps: int = 1000,
        burn_in: float = 100.0,
        alpha: float = 0.1,
        init_amplitude: float = 0.1,
        seed: int | None = None,
    ) -> None:
        self.solver = NumpyKSSolver()
        self.nu_range = nu_range
        self.y_ref_range = y_ref_range
        self.frame_skip = frame_skip
        self.max_steps = max_steps
        self.burn_in_steps = round(burn_in / self.solver.dt)
        self.alpha = alpha
        self.init_amplitude = init_amplitude
        stride = self.solver.n_points // n_sensors
        self.sensor_index = np.arange(n_sensors) * stride + stride // 2
        self.rng = np.random.default_rng(seed)
        self.y = np.zeros(self.solver.n_points)
        self.y_ref = 0.0
        self.nu = 0.0
        self.k = 0

    def reset(self) -> np.ndarray:
        """Start an episode; returns the first observation (the state at the sensors)."""
        self.y_ref = float(self.rng.uniform(*self.y_ref_range))
        self.nu = float(self.rng.uniform(*self.nu_range))
        modes = np.arange(1, 5)
        phase = 2 * math.pi * modes[:, None] * self.solver.x[None, :] / self.solver.length
        c = self.rng.standard_normal((2, 4))
        y = self.init_amplitude * (c[0] @ np.cos(phase) + c[1] @ np.sin(phase))
        if self.burn_in_steps:
            y = self.solver.step(y, np.zeros(self.solver.n_actuators), self.nu, self.burn_in_steps)
        self.y = y
        self.k = 0
        return self.y[self.sensor_index].copy()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Apply ``action`` (held for ``frame_skip`` solver steps); returns ``(obs, reward, done)``."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        state_cost = float(np.mean((self.y - self.y_ref) ** 2))
        action_cost = self.alpha * float(np.mean(action**2))
        self.y = self.solver.step(self.y, action, self.nu, self.frame_skip)
        self.k += 1
        done = self.k >= self.max_steps or not bool(np.isfinite(self.y).all())
        return self.y[self.sensor_index].copy(), -(state_cost + action_cost), done


def _gyre_velocity(p: np.ndarray, t: float, A: float, eps: float, omega: float) -> np.ndarray:
    a = eps * math.sin(omega * t)
    b = 1.0 - 2.0 * a
    x, y = p[0], p[1]
    f = a * x * x + b * x
    df_dx = 2.0 * a * x + b
    return np.array(
        (
            -math.pi * A * math.sin(math.pi * f) * math.cos(math.pi * y),
            math.pi * A * math.cos(math.pi * f) * math.sin(math.pi * y) * df_dx,
        )
    )


def gyre_rk4_step(
    p: np.ndarray, t: float, control: np.ndarray, A: float, eps: float, omega: float, dt: float
) -> np.ndarray:
    """One classical RK4 step of ``dp/dt = v(p, t) + control`` for one particle ``p`` of shape ``(2,)``."""
    half = 0.5 * dt
    k1 = _gyre_velocity(p, t, A, eps, omega) + control
    k2 = _gyre_velocity(p + half * k1, t + half, A, eps, omega) + control
    k3 = _gyre_velocity(p + half * k2, t + half, A, eps, omega) + control
    k4 = _gyre_velocity(p + dt * k3, t + dt, A, eps, omega) + control
    return p + (dt / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


class NumpyGyreEnv:
    """One particle steered through the double gyre: ``step(action) -> (obs, reward, done)``.

    ``obs = [x, y, k / max_steps]``; reward ``-|p - target|^2 - alpha |a|^2`` on the position before the
    step; control velocity ``speed * a``; position clamped to ``[0, 2] x [0, 1]``; the episode ends at
    the goal (squared distance below ``goal_tolerance``) or after ``max_steps`` steps.
    """

    def __init__(
        self,
        A_range: tuple[float, float] = (0.1, 0.1),
        omega_range: tuple[float, float] = (2 * math.pi / 10, 2 * math.pi / 10),
        eps: float = 0.25,
        dt: float = 0.1,
        max_steps: int = 800,
        speed: float = 0.2,
        alpha: float = 0.1,
        goal_tolerance: float = 0.005,
        seed: int | None = None,
    ) -> None:
        self.A_range, self.omega_range, self.eps = A_range, omega_range, eps
        self.dt, self.max_steps, self.speed, self.alpha = dt, max_steps, speed, alpha
        self.goal_tolerance = goal_tolerance
        self.rng = np.random.default_rng(seed)
        self.low = np.array((0.0, 0.0))
        self.high = np.array((2.0, 1.0))
        self.p = np.zeros(2)
        self.target = np.zeros(2)
        self.A = A_range[0]
        self.omega = omega_range[0]
        self.k = 0

    def _observe(self) -> np.ndarray:
        return np.array((self.p[0], self.p[1], self.k / self.max_steps))

    def reset(self) -> np.ndarray:
        """Draw start, target, ``A`` and ``omega``; returns the first observation."""
        self.p = self.rng.uniform((0.1, 0.1), (1.9, 0.9))
        self.target = self.rng.uniform((0.1, 0.1), (1.9, 0.9))
        self.A = float(self.rng.uniform(*self.A_range))
        self.omega = float(self.rng.uniform(*self.omega_range))
        self.k = 0
        return self._observe()

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool]:
        """Move the particle for one ``dt`` with control ``speed * action``; returns ``(obs, reward, done)``."""
        action = np.clip(np.asarray(action, dtype=np.float64), -1.0, 1.0)
        reward = -float(np.sum((self.p - self.target) ** 2)) - self.alpha * float(np.sum(action**2))
        p = gyre_rk4_step(self.p, self.k * self.dt, self.speed * action, self.A, self.eps, self.omega, self.dt)
        self.p = np.minimum(np.maximum(p, self.low), self.high)
        self.k += 1
        reached = float(np.sum((self.p - self.target) ** 2)) < self.goal_tolerance
        return self._observe(), reward, reached or self.k >= self.max_steps


# ---------------------------------------------------------------------------------------------- checks
def check_ks(horizon: float = 2.0, amplitude: float = 0.1, seed: int = 0) -> float:
    """Max abs difference between the numpy CNAB2 solver and ``hyperrl``'s ETDRK4 (float64) over ``horizon``.

    Small amplitude, random actions in ``[-1, 1]`` (changed every control interval) and ``nu = 0.1``.
    """
    import torch

    from hyperrl.dynamics import KSSolver

    rng = np.random.default_rng(seed)
    ref = NumpyKSSolver()
    ours = KSSolver(dtype=torch.float64)
    np.testing.assert_allclose(ours.actuators.numpy(), ref.actuators, atol=1e-14)
    modes = np.arange(1, 5)
    phase = 2 * math.pi * modes[:, None] * ref.x[None, :] / ref.length
    c = rng.standard_normal((2, 4))
    y_np = amplitude * (c[0] @ np.cos(phase) + c[1] @ np.sin(phase))
    y_t = torch.from_numpy(y_np.copy())
    nu = 0.1
    worst = 0.0
    n_controls = round(horizon / (2 * ref.dt))
    for _ in range(n_controls):
        action = amplitude * rng.uniform(-1.0, 1.0, ref.n_actuators)
        y_np = ref.step(y_np, action, nu, n_steps=2)
        y_t = ours.advance(y_t, torch.from_numpy(action), nu, n_steps=2)
        worst = max(worst, float(np.max(np.abs(y_np - y_t.numpy()))))
    return worst


def check_gyre(n: int = 200, seed: int = 0) -> float:
    """Max abs difference between :func:`gyre_rk4_step` and ``hyperrl.dynamics.gyre_step`` (float64)."""
    import torch

    from hyperrl.dynamics import gyre_step

    rng = np.random.default_rng(seed)
    worst = 0.0
    for _ in range(n):
        p = rng.uniform((0.0, 0.0), (2.0, 1.0))
        control = 0.2 * rng.uniform(-1.0, 1.0, 2)
        t = float(rng.uniform(0.0, 80.0))
        A = float(rng.uniform(0.1, 0.4))
        omega = float(rng.uniform(2 * math.pi / 10, 2 * math.pi / 2))
        ours = gyre_step(torch.from_numpy(p), t, torch.from_numpy(control), A, 0.25, omega, 0.1)
        worst = max(worst, float(np.max(np.abs(gyre_rk4_step(p, t, control, A, 0.25, omega, 0.1) - ours.numpy()))))
    return worst


def run_checks() -> bool:
    """Print and assert both agreement checks; returns True when both pass."""
    ks_err = check_ks()
    gyre_err = check_gyre()
    ks_ok, gyre_ok = ks_err < 1e-3, gyre_err < 1e-12
    print(
        f"KS   numpy CNAB2 vs hyperrl ETDRK4 (float64, 2 time units, amplitude 0.1): max |diff| = {ks_err:.3e}"
        f" -> {'ok' if ks_ok else 'FAIL'} (< 1e-3)"
    )
    print(
        f"Gyre numpy RK4 vs hyperrl gyre_step (float64, 200 random steps):       max |diff| = {gyre_err:.3e}"
        f" -> {'ok' if gyre_ok else 'FAIL'} (< 1e-12)"
    )
    return ks_ok and gyre_ok


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--check", action="store_true", help="compare against hyperrl.dynamics and exit")
    args = parser.parse_args(argv)
    if args.check:
        return 0 if run_checks() else 1
    env = NumpyKSEnv(seed=0, burn_in=10.0)
    obs = env.reset()
    obs, reward, done = env.step(np.zeros(8))
    print(f"NumpyKSEnv: obs {np.round(obs, 3)}, reward {reward:.4f}, done {done}")
    genv = NumpyGyreEnv(seed=0)
    genv.reset()
    gobs, greward, gdone = genv.step(np.zeros(2))
    print(f"NumpyGyreEnv: obs {np.round(gobs, 3)}, reward {greward:.4f}, done {gdone}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

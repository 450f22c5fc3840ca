"""Physics checks of the forced, controlled Kuramoto–Sivashinsky solver (SPEC §3).

Every expectation here is a known fact about the PDE or the numerical method (convergence order,
conservation, linear growth rates from k^2 - k^4, attractor statistics), not the solver's own output.
"""

from __future__ import annotations

import math

import pytest
import torch

from hyperrl.dynamics import KSSolver

L = 22.0
N = 64
F64 = torch.float64


def grid(n: int = N) -> torch.Tensor:
    return L * torch.arange(n, dtype=F64) / n


def smooth_state(x: torch.Tensor, amplitude: float) -> torch.Tensor:
    """A zero-mean combination of the three longest waves."""
    q = 2 * math.pi * x / L
    return amplitude * (torch.cos(q) + 0.5 * torch.sin(2 * q) + 0.3 * torch.cos(3 * q))


def on_attractor(solver: KSSolver, batch: int, seed: int, t_burn: float = 100.0) -> torch.Tensor:
    """States after ``t_burn`` uncontrolled time units from small random smooth data (on the attractor)."""
    g = torch.Generator().manual_seed(seed)
    q = 2 * math.pi * solver.x.to(F64) / L
    n = torch.arange(1, 5, dtype=F64)
    c = 0.1 * torch.randn(batch, 2, 4, generator=g, dtype=F64)
    y0 = c[:, 0] @ torch.cos(n[:, None] * q) + c[:, 1] @ torch.sin(n[:, None] * q)
    zeros = torch.zeros(batch, solver.n_actuators, dtype=solver.dtype)
    return solver.advance(y0.to(solver.dtype), zeros, 0.0, round(t_burn / solver.dt))


def observed_orders(errors: list[float], ratio: float = 2.0) -> list[float]:
    return [math.log(errors[i] / errors[i + 1]) / math.log(ratio) for i in range(len(errors) - 1)]


# ---------------------------------------------------------------------------------------- accuracy
def test_etdrk4_fourth_order_convergence():
    """Global error at T = 10 for dt = 0.04, 0.02, 0.01 against dt = 0.00125: order 4.

    The errors (~8e-9 ... 4e-11) sit far above float64 round-off (~1e-14). At larger dt (0.1 - 0.25)
    the Cox–Matthews scheme shows the known stiff order reduction on N = 64 (observed ~3), so the
    asymptotic regime is what is checked here; see the non-stiff check below for the classical order.
    """
    x = grid()
    y0 = smooth_state(x, 0.1)
    T = 10.0
    zeros = torch.zeros(8, dtype=F64)  # no action on the 8 actuators

    def run(dt: float) -> torch.Tensor:
        solver = KSSolver(dt=dt, dtype=F64)
        return solver.advance(y0, zeros, 0.0, round(T / dt))

    reference = run(0.00125)
    errors = [(run(dt) - reference).abs().max().item() for dt in (0.04, 0.02, 0.01)]
    assert min(errors) > 1e-12, f"errors {errors} too close to round-off to measure an order"
    orders = observed_orders(errors)
    assert all(3.5 < p < 4.5 for p in orders), f"observed orders {orders}, errors {errors}"


def test_etdrk4_classical_order_on_non_stiff_truncation():
    """With N = 8 (k_max^4 ~ 1.7) the problem is not stiff: ETDRK4 shows its classical order 4 at large dt."""
    n = 8
    y0 = smooth_state(grid(n), 0.5)
    zeros = torch.zeros(8, dtype=F64)
    T = 5.0

    def run(dt: float) -> torch.Tensor:
        return KSSolver(n_points=n, dt=dt, dtype=F64).advance(y0, zeros, 0.0, round(T / dt))

    reference = run(0.005)
    errors = [(run(dt) - reference).abs().max().item() for dt in (0.5, 0.25, 0.125)]
    orders = observed_orders(errors)
    assert all(3.5 < p < 4.5 for p in orders), f"observed orders {orders}, errors {errors}"


def test_controlled_trajectory_matches_sixteen_substeps():
    """100 control steps (dt = 0.1, random held actions, nu = 0.1) on the attractor vs dt / 16."""
    coarse = KSSolver(dt=0.1, dtype=F64)
    fine = KSSolver(dt=0.1 / 16, dtype=F64)
    y = on_attractor(coarse, batch=2, seed=1)
    assert (y**2).mean() > 0.5  # really on the chaotic attractor, not near zero
    y_fine = y.clone()
    g = torch.Generator().manual_seed(2)
    nu = torch.tensor([0.1, -0.2], dtype=F64)
    worst = 0.0
    for _ in range(100):
        a = 2 * torch.rand(2, 8, generator=g, dtype=F64) - 1
        y = coarse.step(y, a, nu)
        y_fine = fine.advance(y_fine, a, nu, 16)
        worst = max(worst, (y - y_fine).abs().max().item())
    assert worst < 1e-3, f"max abs deviation {worst}"


# ---------------------------------------------------------------------------------------- physics
def test_spatial_mean_conserved_without_actuation():
    """The nonlinear term is a derivative and cos(4 pi x / L) has zero mean: d/dt mean(s) = 0 for any nu."""
    solver = KSSolver(dtype=F64)
    x = grid()
    y0 = smooth_state(x, 1.0) + 0.3
    y0 = y0.expand(3, N).clone()
    nu = torch.tensor([0.0, 0.25, -0.25], dtype=F64)
    y = solver.advance(y0, torch.zeros(3, 8, dtype=F64), nu, 2000)
    assert torch.isfinite(y).all()
    assert (y - y0).abs().max() > 0.1  # the state did evolve (chaotically)
    drift = (y.mean(-1) - 0.3).abs().max().item()
    assert drift < 1e-10, drift


# Linear growth rates k^2 - k^4, k = 2 pi n / 22, of modes n = 1..4 (SPEC §3, literature values).
LITERATURE_RATES = [0.0749, 0.2198, 0.1952, -0.398]


def test_linear_growth_rates_of_modes_1_to_4():
    solver = KSSolver(dtype=F64)
    x = grid()
    modes = torch.arange(1, 5)
    y0 = 1e-8 * torch.cos(2 * math.pi * modes[:, None].to(F64) * x / L)
    zeros = torch.zeros(4, 8, dtype=F64)
    amp0 = torch.fft.rfft(y0).abs()[torch.arange(4), modes]
    rates = []
    for T in (10.0, 20.0):
        y = solver.advance(y0, zeros, 0.0, round(T / solver.dt))
        amp = torch.fft.rfft(y).abs()[torch.arange(4), modes]
        rates.append((torch.log(amp / amp0) / T).tolist())
    for measured in rates:  # same rate over [0, 10] and [0, 20]: a pure exponential
        for n, (r, expected) in enumerate(zip(measured, LITERATURE_RATES, strict=True), start=1):
            assert r == pytest.approx(expected, abs=2e-4), f"mode {n}: rate {r}, expected {expected}"


def test_nu_forcing_sign_and_shape():
    """s_t = ... - nu cos(4 pi x / L): from s = 0 the state moves to -nu dt cos(4 pi x / L)."""
    x = grid()
    profile = torch.cos(4 * math.pi * x / L)
    nu, dt = 0.1, 1e-3
    s = KSSolver(dt=dt, dtype=F64).step(torch.zeros(N, dtype=F64), torch.zeros(8, dtype=F64), nu)
    expected = -nu * dt * profile
    assert (s - expected).abs().max() < 2e-4 * nu * dt
    # Over a long step the linear mode n = 2 (rate lam = k^2 - k^4, k = 4 pi / L) integrates the constant
    # forcing exactly: s = -nu cos(4 pi x / L) (exp(lam dt) - 1) / lam (nu tiny: the nonlinearity is nil).
    k = 4 * math.pi / L
    lam = k**2 - k**4
    nu, dt = 1e-6, 0.5
    s = KSSolver(dt=dt, dtype=F64).step(torch.zeros(N, dtype=F64), torch.zeros(8, dtype=F64), nu)
    expected = -nu * profile * math.expm1(lam * dt) / lam
    assert (s - expected).abs().max() < 1e-5 * nu * dt


def linear_response(forcing: torch.Tensor, dt: float) -> torch.Tensor:
    """Exact solution at ``dt`` of s_t = -s_xx - s_xxxx + forcing from s = 0: (exp(lam dt) - 1) / lam per mode."""
    k = 2 * math.pi / L * torch.arange(N // 2 + 1, dtype=F64)
    lam = k**2 - k**4
    factor = torch.where(lam == 0, torch.full_like(lam, dt), torch.expm1(lam * dt) / lam)
    return torch.fft.irfft(torch.fft.rfft(forcing) * factor, n=N)


def test_positive_action_raises_state_near_its_actuator():
    dt = 1e-3
    solver = KSSolver(dt=dt, dtype=F64)
    eye = torch.eye(8, dtype=F64)
    centre = 4 + 8 * torch.arange(8)
    # from rest, over a tiny step: s is the linear response to +psi_i, positive and largest at m_i
    s = solver.step(torch.zeros(8, N, dtype=F64), eye, 0.0)
    x, m = grid(), (torch.arange(8, dtype=F64)[:, None] + 0.5) * L / 8
    d = torch.minimum((x - m).abs(), L - (x - m).abs())
    psi = 0.5 * torch.exp(-((d / 0.8) ** 2))
    assert torch.equal(s.argmax(-1), centre)
    assert (s[torch.arange(8), centre] > 0).all()
    assert (s - linear_response(psi, dt)).abs().max() < 1e-6 * dt  # the nonlinearity is O(dt^3) here
    assert (s / dt - psi).abs().max() < 0.02  # ... which is dt * psi up to the k^4 smoothing
    # on the attractor, over one control step, +a_i raises s near m_i relative to no action
    solver = KSSolver(dt=0.1, dtype=F64)
    y = on_attractor(solver, batch=1, seed=3).expand(8, N)
    diff = solver.step(y, eye, 0.0) - solver.step(y, torch.zeros(8, 8, dtype=F64), 0.0)
    centre = 4 + 8 * torch.arange(8)
    assert (diff[torch.arange(8), centre] > 0).all()
    assert ((diff.argmax(-1) - centre).abs() <= 1).all()


# ---------------------------------------------------------------------------------------- dtypes
def test_float32_shapes_dtype_and_agreement_with_float64():
    s32 = KSSolver()  # float32 by default
    s64 = KSSolver(dtype=F64)
    assert s32.x.dtype == torch.float32 and s32.actuators.dtype == torch.float32
    y0 = smooth_state(grid(), 1.0).expand(3, 5, N)
    g = torch.Generator().manual_seed(0)
    a = 2 * torch.rand(3, 5, 8, generator=g, dtype=F64) - 1
    nu = torch.linspace(-0.25, 0.25, 15, dtype=F64).reshape(3, 5)
    y32 = s32.step(y0.float(), a.float(), nu.float())
    assert y32.shape == (3, 5, N) and y32.dtype == torch.float32
    # batched with a scalar nu and a per-sample nu agree
    y_scalar_nu = s32.step(y0.float(), a.float(), 0.1)
    assert torch.allclose(y_scalar_nu, s32.step(y0.float(), a.float(), torch.full((3, 5), 0.1)))
    # short horizon (t = 10, well before the ~50 time units where float32 and float64 separate)
    y32 = s32.advance(y0.float(), a.float(), nu.float(), 100)
    y64 = s64.advance(y0, a, nu, 100)
    assert y32.dtype == torch.float32 and torch.isfinite(y32).all()
    assert (y32.double() - y64).abs().max() < 1e-3


def _mean_square_on_attractor(dtype: torch.dtype) -> float:
    solver = KSSolver(dtype=dtype)
    batch = 32
    y = on_attractor(solver, batch=batch, seed=4)  # t = 0 ... 100 discarded
    zeros = torch.zeros(batch, 8, dtype=dtype)
    total, count = 0.0, 0
    for _ in range(500):  # t = 100 ... 600, sampled every time unit
        y = solver.advance(y, zeros, 0.0, 10)
        total += (y.double() ** 2).mean().item()
        count += 1
    return total / count


def test_time_averaged_energy_on_attractor():
    """<s^2> on the L = 22 attractor is about 1.40 (32 trajectories x 500 time units; std error ~0.005)."""
    assert _mean_square_on_attractor(F64) == pytest.approx(1.40, abs=0.05)


def test_time_averaged_energy_on_attractor_float32():
    """Float32 trajectories separate from float64 pointwise but sample the same attractor."""
    assert _mean_square_on_attractor(torch.float32) == pytest.approx(1.40, abs=0.05)


def test_step_rejects_wrong_shapes():
    solver = KSSolver(dtype=F64)
    with pytest.raises(ValueError, match="actions must have last dimension 8"):
        solver.step(torch.zeros(N, dtype=F64), torch.zeros(7, dtype=F64), 0.0)
    with pytest.raises(ValueError, match="state must have last dimension 64"):
        solver.step(torch.zeros(N + 1, dtype=F64), torch.zeros(8, dtype=F64), 0.0)


@pytest.mark.parametrize("c", [0.7, 30.0])
def test_galilean_invariance_and_stability_at_large_mean(c):
    """s(x, t) = c + w(x - c t, t) solves KS whenever w does: a large mean only translates the state.

    A saturating policy can push the mean to ~50 within an episode; the solver must stay stable there
    (the reference CNAB2 scheme needs 15 substeps for that).
    """
    solver = KSSolver(dtype=torch.float64)
    x = solver.x
    w0 = torch.cos(2 * math.pi * x / solver.length) + 0.3 * torch.sin(6 * math.pi * x / solver.length)
    no_action = torch.zeros(8, dtype=torch.float64)
    n_steps, t = 200, 200 * solver.dt
    w = solver.advance(w0, no_action, 0.0, n_steps)
    s = solver.advance(w0 + c, no_action, 0.0, n_steps)
    k = 2 * math.pi / solver.length * torch.arange(33, dtype=torch.float64)
    shifted = torch.fft.irfft(torch.fft.rfft(w) * torch.exp(-1j * k * c * t), n=64)
    torch.testing.assert_close(s - c, shifted, rtol=0, atol=1e-6)

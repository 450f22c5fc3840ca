"""Physics checks of the double gyre, its RK4 particle integrator and its FTLE field (SPEC §4)."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.integrate import solve_ivp

from hyperrl.dynamics import double_gyre_velocity, ftle_field, gyre_step

F64 = torch.float64
OMEGA = 2 * math.pi / 10
PARAMS = [(0.1, 0.25, OMEGA), (0.4, 0.1, 2 * math.pi / 2), (0.25, 0.45, 1.3)]


def stream_function(x, y, t, A, eps, omega):
    """phi = A sin(pi f) sin(pi y), f = eps sin(omega t) x^2 + (1 - 2 eps sin(omega t)) x (paper eq. 13)."""
    a = eps * torch.sin(omega * t)
    f = a * x**2 + (1 - 2 * a) * x
    return A * torch.sin(math.pi * f) * torch.sin(math.pi * y)


def random_points(n: int, seed: int) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    x = 2 * torch.rand(n, generator=g, dtype=F64)
    y = torch.rand(n, generator=g, dtype=F64)
    t = 30 * torch.rand(n, generator=g, dtype=F64) - 10
    return x, y, t


@pytest.mark.parametrize("A, eps, omega", PARAMS)
def test_velocity_is_the_stream_function_curl_and_divergence_free(A, eps, omega):
    x, y, t = random_points(500, seed=0)
    x.requires_grad_(True)
    y.requires_grad_(True)
    u, v = double_gyre_velocity(x, y, t, A, eps, omega)
    # each output depends only on its own point, so the gradient of the sum is the pointwise derivative
    du_dx, du_dy = torch.autograd.grad(u.sum(), (x, y), retain_graph=True)
    dv_dx, dv_dy = torch.autograd.grad(v.sum(), (x, y))
    assert (du_dx + dv_dy).abs().max() < 1e-10
    assert du_dx.abs().max() > 0.1  # not trivially zero
    # u = -dphi/dy, v = dphi/dx with phi computed here from the paper's formula
    phi_x, phi_y = torch.autograd.grad(stream_function(x, y, t, A, eps, omega).sum(), (x, y))
    assert torch.allclose(u, -phi_y, rtol=0, atol=1e-12)
    assert torch.allclose(v, phi_x, rtol=0, atol=1e-12)


def test_divergence_by_finite_differences():
    x, y, t = random_points(200, seed=1)
    x, y = 0.01 + 0.99 * x, 0.01 + 0.98 * y  # keep the stencil inside [0, 2] x [0, 1]
    h = 1e-5
    for A, eps, omega in PARAMS:
        u_p, _ = double_gyre_velocity(x + h, y, t, A, eps, omega)
        u_m, _ = double_gyre_velocity(x - h, y, t, A, eps, omega)
        _, v_p = double_gyre_velocity(x, y + h, t, A, eps, omega)
        _, v_m = double_gyre_velocity(x, y - h, t, A, eps, omega)
        div = (u_p - u_m + v_p - v_m) / (2 * h)
        scale = ((u_p - u_m).abs() / (2 * h)).max()
        assert div.abs().max() < 1e-8 * max(1.0, scale.item()), (A, eps, omega)


def wall_particles(s: torch.Tensor) -> torch.Tensor:
    """Rows: 19 particles on x = 0, then on x = 2, on y = 0, on y = 1."""
    zero, one = torch.zeros_like(s), torch.ones_like(s)
    return torch.cat(
        (
            torch.stack((zero, s), -1),
            torch.stack((2 * one, s), -1),
            torch.stack((2 * s, zero), -1),
            torch.stack((2 * s, one), -1),
        )
    )


@pytest.mark.parametrize("A, eps, omega", PARAMS)
def test_walls_are_invariant(A, eps, omega):
    """No flow through the walls; particles started on a wall stay on the domain boundary (800 RK4 steps).

    x = 0 and y = 0 are exact (sin 0 = 0, f(0) = 0): those particles never leave their wall. On x = 2 and
    y = 1 the normal velocity is round-off (sin(2 pi) ~ 2e-16), and near the saddle corners the wall is
    normally repelling (du/dx = pi^2 A (1 + 2a) at (2, 1)), so in strong flows round-off can carry a
    particle round the corner onto the adjacent wall; it still never leaves the boundary.
    """
    s = torch.linspace(0.05, 0.95, 19, dtype=F64)
    t = torch.linspace(0.0, 20.0, 19, dtype=F64)
    zero, one = torch.zeros_like(s), torch.ones_like(s)
    # normal velocity vanishes on the four walls, at all times
    assert double_gyre_velocity(zero, s, t, A, eps, omega)[0].abs().max() == 0
    assert double_gyre_velocity(2 * one, s, t, A, eps, omega)[0].abs().max() < 1e-14
    assert double_gyre_velocity(2 * s, zero, t, A, eps, omega)[1].abs().max() == 0
    assert double_gyre_velocity(2 * s, one, t, A, eps, omega)[1].abs().max() < 1e-14
    assert double_gyre_velocity(2 * s, one, t, A, eps, omega)[0].abs().max() > 0.01  # tangential flow
    p = start = wall_particles(s)
    for k in range(800):
        p = gyre_step(p, 0.1 * k, None, A, eps, omega, 0.1)
    n = s.numel()
    assert torch.all(p[:n, 0] == 0) and torch.all(p[2 * n : 3 * n, 1] == 0)
    distance_to_boundary = torch.stack((p[:, 0], 2 - p[:, 0], p[:, 1], 1 - p[:, 1]), -1).amin(-1)
    assert distance_to_boundary.abs().max() < 1e-12
    assert (p - start).abs().max() > 0.05  # they did move along the walls


def test_walls_are_invariant_for_the_paper_gyre():
    """At the paper's gyre (A = 0.1, eps = 0.25, omega = 2 pi / 10) every particle stays on its own wall."""
    s = torch.linspace(0.05, 0.95, 19, dtype=F64)
    p = wall_particles(s)
    for k in range(800):
        p = gyre_step(p, 0.1 * k, None, 0.1, 0.25, OMEGA, 0.1)
    n = s.numel()
    assert p[:n, 0].abs().max() < 1e-12
    assert (p[n : 2 * n, 0] - 2).abs().max() < 1e-12
    assert p[2 * n : 3 * n, 1].abs().max() < 1e-12
    assert (p[3 * n :, 1] - 1).abs().max() < 1e-12


def test_rk4_matches_dop853_along_a_controlled_path():
    """100 RK4 steps of dt = 0.1 with true time and a control held over each step vs solve_ivp (DOP853)."""
    A, eps, omega, dt = 0.1, 0.25, OMEGA, 0.1
    rng = np.random.default_rng(0)
    controls = 0.2 * rng.uniform(-1, 1, size=(100, 2))
    t0 = 3.7  # start mid-period: the time argument must be the true time

    def rhs(t, p, c):
        u, v = double_gyre_velocity(
            torch.tensor(p[0:1], dtype=F64), torch.tensor(p[1:2], dtype=F64), float(t), A, eps, omega
        )
        return [u.item() + c[0], v.item() + c[1]]

    p_rk4 = torch.tensor([0.7, 0.4], dtype=F64)
    p_ref = np.array([0.7, 0.4])
    worst = travelled = 0.0
    for k, c in enumerate(controls):
        t = t0 + k * dt
        p_rk4 = gyre_step(p_rk4, t, torch.tensor(c, dtype=F64), A, eps, omega, dt)
        sol = solve_ivp(rhs, (t, t + dt), p_ref, method="DOP853", rtol=1e-10, atol=1e-12, args=(c,))
        p_ref = sol.y[:, -1]
        assert 0 < p_ref[0] < 2 and 0 < p_ref[1] < 1, "path left the domain: pick another control sequence"
        worst = max(worst, float(np.abs(p_rk4.numpy() - p_ref).max()))
        travelled = max(travelled, float(np.abs(p_ref - [0.7, 0.4]).max()))
    assert travelled > 0.2  # the particle went some way round the gyre
    assert worst < 2e-6, worst  # measured 1.0e-6: RK4's own truncation error at dt = 0.1


def test_rk4_is_fourth_order():
    A, eps, omega = 0.1, 0.25, OMEGA
    p0 = torch.tensor([[0.3, 0.6], [1.5, 0.2]], dtype=F64)
    T = 4.0

    def run(dt: float) -> torch.Tensor:
        p = p0
        for k in range(round(T / dt)):
            p = gyre_step(p, k * dt, None, A, eps, omega, dt)
        return p

    ref = run(0.0025)
    errors = [(run(dt) - ref).abs().max().item() for dt in (0.4, 0.2, 0.1)]
    orders = [math.log2(errors[i] / errors[i + 1]) for i in range(2)]
    assert all(3.5 < q < 4.5 for q in orders), (orders, errors)


def test_velocity_is_time_periodic():
    x, y, t = random_points(300, seed=2)
    u0, v0 = double_gyre_velocity(x, y, t, 0.1, 0.25, OMEGA)
    u1, v1 = double_gyre_velocity(x, y, t + 10.0, 0.1, 0.25, OMEGA)
    assert torch.allclose(u0, u1, rtol=0, atol=1e-12) and torch.allclose(v0, v1, rtol=0, atol=1e-12)
    u2, _ = double_gyre_velocity(x, y, t + 5.0, 0.1, 0.25, OMEGA)  # half a period later: different
    assert (u0 - u2).abs().max() > 0.05


# ---------------------------------------------------------------------------------------- FTLE
def test_ftle_mean_matches_reference_value():
    xs, ys, field = ftle_field(0.1, 0.25, 2 * math.pi / 10, t0=0.0, horizon=10.0, dt=0.1, nx=300, ny=150)
    assert field.shape == (150, 300)
    assert torch.allclose(xs, torch.linspace(0, 2, 300, dtype=F64))
    assert torch.allclose(ys, torch.linspace(0, 1, 150, dtype=F64))
    assert torch.isfinite(field).all()
    assert field.mean().item() == pytest.approx(0.184, abs=0.003)
    assert 0.4 < field.max().item() < 0.7  # the ridge (0.54 on this grid)


def test_ftle_of_a_motionless_flow_is_zero():
    _, _, field = ftle_field(0.0, 0.25, OMEGA, horizon=5.0, nx=20, ny=10)
    assert field.abs().max() < 1e-12


def test_backward_ftle_is_the_mirrored_forward_field():
    """(x, y, t) -> (2 - x, 1 - y, -t) maps trajectories to trajectories: phi(2-x, 1-y, -t) = -phi(x, y, t).

    So the backward flow map from t0 = 0 is the mirrored forward one and, since the mirror's Jacobian is
    -I, the backward FTLE at p equals the forward FTLE at the mirror of p. RK4 with mirrored step times
    keeps this exactly; what is left is round-off amplified by the stretching.
    """
    args = dict(t0=0.0, dt=0.1, nx=120, ny=60)
    _, _, fwd = ftle_field(0.1, 0.25, OMEGA, horizon=10.0, **args)
    _, _, bwd = ftle_field(0.1, 0.25, OMEGA, horizon=-10.0, **args)
    mirrored = fwd.flip(0).flip(1)
    discrepancy = (bwd - mirrored).abs().max().item()
    assert discrepancy < 1e-10, discrepancy  # measured 2.5e-14 here (4.6e-13 on 300 x 150)
    # meaningful: the fields are not symmetric by themselves, nor equal to each other
    assert (fwd - mirrored).abs().max() > 0.05
    assert (bwd - fwd).abs().max() > 0.05
    # the identity also holds at another phase, mirrored in time: backward from t0 vs forward from -t0
    _, _, fwd_b = ftle_field(0.1, 0.25, OMEGA, t0=-2.5, horizon=10.0, dt=0.1, nx=40, ny=20)
    _, _, bwd_b = ftle_field(0.1, 0.25, OMEGA, t0=2.5, horizon=-10.0, dt=0.1, nx=40, ny=20)
    assert (bwd_b - fwd_b.flip(0).flip(1)).abs().max() < 1e-10

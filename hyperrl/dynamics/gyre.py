"""The time-periodic double-gyre flow (Shadden et al. 2005), controlled particles, and its FTLE field.

    phi(x, y, t) = A sin(pi f(x, t)) sin(pi y),   f = eps sin(omega t) x^2 + (1 - 2 eps sin(omega t)) x,
    dx/dt = -d phi / dy + u_x,   dy/dt = d phi / dx + u_y,   on [0, 2] x [0, 1].

Pure torch, batched by broadcasting; no RL in this module.
"""

from __future__ import annotations

import math

import torch

from hyperrl.common.checks import resolve_device

__all__ = ["double_gyre_velocity", "gyre_step", "ftle_field", "DOMAIN"]

DOMAIN = ((0.0, 2.0), (0.0, 1.0))
TensorLike = torch.Tensor | float


def double_gyre_velocity(
    x: torch.Tensor, y: torch.Tensor, t: TensorLike, A: TensorLike, eps: TensorLike, omega: TensorLike
) -> tuple[torch.Tensor, torch.Tensor]:
    """Velocity ``(u, v)`` of the double gyre at positions ``(x, y)`` and times ``t`` (all broadcast).

    Example:
        >>> import torch
        >>> from hyperrl.dynamics import double_gyre_velocity
        >>> u, v = double_gyre_velocity(torch.tensor([0.5]), torch.tensor([0.5]), 0.0, 0.1, 0.25, 0.628)
        >>> abs(float(v)) < 1e-6  # at t = 0 the flow is the steady double gyre: no v at the centre
        True
    """
    a = eps * torch.sin(torch.as_tensor(omega * t, dtype=x.dtype, device=x.device))
    b = 1 - 2 * a
    f = a * x * x + b * x
    df_dx = 2 * a * x + b
    pi = math.pi
    u = -pi * A * torch.sin(pi * f) * torch.cos(pi * y)
    v = pi * A * torch.cos(pi * f) * torch.sin(pi * y) * df_dx
    return u, v


def _rhs(p: torch.Tensor, t: TensorLike, control: torch.Tensor | None, A, eps, omega) -> torch.Tensor:
    u, v = double_gyre_velocity(p[..., 0], p[..., 1], t, A, eps, omega)
    vel = torch.stack((u, v), dim=-1)
    return vel if control is None else vel + control


def gyre_step(
    p0: torch.Tensor,
    t: TensorLike,
    control: torch.Tensor | None,
    A: TensorLike,
    eps: TensorLike,
    omega: TensorLike,
    dt: float,
) -> torch.Tensor:
    """One classical RK4 step of ``dp/dt = v(p, t) + control`` from time ``t`` with the control held.

    ``p0`` is ``(..., 2)``; ``control`` is ``(..., 2)`` (a physical velocity) or ``None``; ``t``, ``A``,
    ``eps``, ``omega`` broadcast against ``p0[..., 0]``. ``dt`` may be negative (backward in time).
    The position is not clamped: keeping particles inside the domain is the caller's choice.
    """
    if p0.shape[-1] != 2:
        raise ValueError(f"gyre_step: positions must have last dimension 2, got shape {tuple(p0.shape)}")
    if control is not None and control.shape[-1] != 2:
        raise ValueError(f"gyre_step: control must have last dimension 2, got shape {tuple(control.shape)}")
    if dt == 0 or not math.isfinite(dt):
        raise ValueError(f"gyre_step: dt must be a non-zero finite number, got {dt}")
    half = 0.5 * dt
    k1 = _rhs(p0, t, control, A, eps, omega)
    k2 = _rhs(p0 + half * k1, t + half, control, A, eps, omega)
    k3 = _rhs(p0 + half * k2, t + half, control, A, eps, omega)
    k4 = _rhs(p0 + dt * k3, t + dt, control, A, eps, omega)
    return p0 + (dt / 6.0) * (k1 + 2 * k2 + 2 * k3 + k4)


def ftle_field(
    A: float,
    eps: float,
    omega: float,
    t0: float = 0.0,
    horizon: float = 10.0,
    dt: float = 0.1,
    nx: int = 300,
    ny: float = 150,
    dtype: torch.dtype = torch.float64,
    device: torch.device | str = "cpu",
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Finite-time Lyapunov exponent field of the uncontrolled double gyre.

    Passive particles start on ``linspace(0, 2, nx) x linspace(0, 1, ny)`` at ``t0`` and are advected
    with RK4 over ``horizon`` (negative: backward FTLE, whose ridges are attracting structures).
    The flow-map Jacobian uses central differences (one-sided at the edges), and
    ``FTLE = ln sqrt(lambda_max(J^T J)) / |horizon|``.

    Returns:
        ``(xs, ys, field)`` with ``field`` of shape ``(ny, nx)``.

    Example:
        >>> from hyperrl.dynamics import ftle_field
        >>> xs, ys, field = ftle_field(0.1, 0.25, 2 * 3.14159 / 10, nx=60, ny=30)
        >>> field.shape
        torch.Size([30, 60])
    """
    if horizon == 0 or not math.isfinite(horizon):
        raise ValueError(f"ftle_field: horizon must be a non-zero finite number, got {horizon}")
    if not (dt > 0):
        raise ValueError(f"ftle_field: dt must be positive (the sign of horizon sets the direction), got {dt}")
    if nx < 3 or ny < 3:
        raise ValueError(f"ftle_field: need nx, ny >= 3, got nx={nx}, ny={ny}")
    device = resolve_device(device)
    xs = torch.linspace(0.0, 2.0, nx, dtype=dtype, device=device)
    ys = torch.linspace(0.0, 1.0, ny, dtype=dtype, device=device)
    gy, gx = torch.meshgrid(ys, xs, indexing="ij")
    p = torch.stack((gx, gy), dim=-1)
    n_steps = max(1, round(abs(horizon) / dt))
    h = horizon / n_steps
    for k in range(n_steps):
        p = gyre_step(p, t0 + k * h, None, A, eps, omega, h)
    dX_dx, dX_dy = _central_grad(p[..., 0], xs, ys)
    dY_dx, dY_dy = _central_grad(p[..., 1], xs, ys)
    # C = J^T J for J = [[dX/dx, dX/dy], [dY/dx, dY/dy]]
    c11 = dX_dx**2 + dY_dx**2
    c22 = dX_dy**2 + dY_dy**2
    c12 = dX_dx * dX_dy + dY_dx * dY_dy
    half_trace = 0.5 * (c11 + c22)
    lam_max = half_trace + torch.sqrt(torch.clamp(half_trace**2 - (c11 * c22 - c12**2), min=0.0))
    field = torch.log(torch.sqrt(torch.clamp(lam_max, min=torch.finfo(dtype).tiny))) / abs(horizon)
    return xs, ys, field


def _central_grad(f: torch.Tensor, xs: torch.Tensor, ys: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    d_dy, d_dx = torch.gradient(f, spacing=(ys, xs), edge_order=1)
    return d_dx, d_dy

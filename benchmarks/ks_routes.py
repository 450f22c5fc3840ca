"""Prototypes of KS-solver speed routes that change the float rounding, measured against ``KSSolver``.

Not in ``hyperrl``: the study's runs must stay reproducible with the code that made them, so a route
that changes any bit would have to beat the solver everywhere to land. Each route is patched into a ``KSSolver`` here
and timed against the unpatched solver in alternating windows (same process, same load); the table
gives solver steps/s (``advance(y, a, nu, 2)``, the env's ``frame_skip``), the ratio, and the largest
difference from the unpatched solver after ``--check-steps`` steps (float32, chaotic: expect round-off
growth, not a bug).

Routes:
- ``dft``: the 64-point ``irfft``/``rfft`` pair of each stage's ``s^2`` as two real matmuls with
  precomputed DFT matrices (``(B, 2K) @ (2K, N)`` and ``(B, N) @ (N, 2K)``): no FFT plan, one GEMM each,
  tensor-core friendly on a GPU.
- ``physical``: the whole step in physical space. Each Fourier multiplier of the scheme is a real
  ``N x N`` (circulant) matrix, so a stage is one ``addmm`` of ``[u, u^2]`` (the constant factors folded
  into stacked matrices) plus a square: 12 kernels per step instead of 8 FFTs and ~25 complex
  multiply-adds. The frame that moves with the mean is anchored at the start of ``advance``: the
  forcing of every step, already rotated, goes through one batched ``irfft``, and the state is rotated
  back once at the end.
- ``real_views``: the stages on (re, im) views, where ``E``/``E2`` (real) and the nonlinear factors
  (imaginary) make real multiply-adds; the phase products stay complex.
- ``compiled_dft``: ``torch.compile`` of one whole step written in real arithmetic with the ``dft``
  squares (compiled once per batch size, during the check steps).

    python benchmarks/ks_routes.py                 # every route at batches 1, 16, 256
    python benchmarks/ks_routes.py --routes physical
    python benchmarks/ks_routes.py --device cuda
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import torch

from hyperrl.common.cli import OneLineArgumentParser
from hyperrl.dynamics import KSSolver


def dft_matrices(n_points: int, dtype: torch.dtype, device: torch.device) -> tuple[torch.Tensor, torch.Tensor]:
    """(forward ``(N, 2K)``, inverse ``(2K, N)``) real matrices of ``rfft`` / ``irfft`` on (re, im) pairs."""
    k_modes = n_points // 2 + 1
    x = torch.arange(n_points, dtype=torch.float64)
    k = torch.arange(k_modes, dtype=torch.float64)
    angle = 2 * math.pi * x[:, None] * k[None, :] / n_points  # (N, K)
    forward = torch.stack((torch.cos(angle), -torch.sin(angle)), dim=-1).reshape(n_points, 2 * k_modes)
    # irfft: u_x = (1/N) [re_0 + re_{N/2} cos(pi x) + 2 sum_{0<k<N/2} (re_k cos - im_k sin)]; the imaginary
    # parts of the DC and Nyquist modes are ignored, as irfft does.
    weight = torch.full((k_modes,), 2.0 / n_points, dtype=torch.float64)
    weight[0] = weight[-1] = 1.0 / n_points
    inverse = torch.stack((weight[:, None] * torch.cos(angle.T), -weight[:, None] * torch.sin(angle.T)), dim=1)
    inverse[0, 1] = 0.0
    inverse[-1, 1] = 0.0
    return forward.to(dtype=dtype, device=device), inverse.reshape(2 * k_modes, n_points).to(dtype=dtype, device=device)


def dft_square(solver: KSSolver) -> Callable[[torch.Tensor], torch.Tensor]:
    """``rfft(irfft(v)^2)`` on (re, im) pair tensors ``(..., K, 2)``, as two real DFT matmuls."""
    forward, inverse = dft_matrices(solver.n_points, solver.dtype, solver.device)
    k_modes = solver.n_points // 2 + 1

    def square(v: torch.Tensor) -> torch.Tensor:
        u = v.flatten(-2) @ inverse
        return (u * u @ forward).unflatten(-1, (k_modes, 2))

    return square


def patch_dft(solver: KSSolver) -> KSSolver:
    """Replace ``solver._square_hat`` by the DFT-matmul route."""
    square_pairs = dft_square(solver)

    def square_hat(v: torch.Tensor) -> torch.Tensor:
        return torch.view_as_complex(square_pairs(torch.view_as_real(v)))

    solver._square_hat = square_hat
    return solver


def _multiplier_matrix(factor: torch.Tensor, n_points: int) -> torch.Tensor:
    """The real ``(N, N)`` matrix ``P`` with ``u @ P == irfft(factor * rfft(u))`` (float64)."""
    eye = torch.eye(n_points, dtype=torch.float64, device=factor.device)
    return torch.fft.irfft(torch.fft.rfft(eye, dim=-1) * factor.to(torch.complex128), n=n_points, dim=-1)


def patch_physical(solver: KSSolver) -> KSSolver:
    """Replace ``solver.advance`` by the physical-space route (same scheme, same moving frame)."""
    n_points, k_modes = solver.n_points, solver.n_points // 2 + 1
    P = {
        name: _multiplier_matrix(getattr(solver, name), n_points)
        for name in ("_E", "_E2", "_QG", "_f1G", "_f2G2", "_f3G")
    }
    stage = torch.cat((P["_E2"], P["_QG"])).to(solver.dtype)  # [u, s] -> E2 u + QG s
    third = torch.cat((P["_E2"], 2 * P["_QG"], -P["_QG"])).to(solver.dtype)  # [a, sb, s0] -> E2 a + QG (2 sb - s0)
    final = torch.cat((P["_E"], P["_f1G"], P["_f2G2"], P["_f2G2"], P["_f3G"])).to(solver.dtype)

    def advance(y0: torch.Tensor, actions: torch.Tensor, nu: torch.Tensor | float, n_steps: int) -> torch.Tensor:
        actions, nu = solver._check_inputs(actions, nu)
        weighted = torch.addcmul(actions @ solver._forcing_weights, nu[..., None], solver._nu_weights, value=-1)
        QF, _, f1F, f2x4F, f3F = torch.view_as_complex(weighted.unflatten(-1, (5, k_modes, 2))).unbind(-2)
        mean_rate = actions @ solver._actuator_means
        mean = y0.mean(-1)
        u = y0 - mean[..., None]
        h, n = solver.dt, int(n_steps)
        start = h * torch.arange(n, dtype=solver.dtype, device=solver.device).reshape((n,) + (1,) * mean.dim())
        frame = mean * start + mean_rate * (start * start / 2)  # the frame's shift at each step's start
        step_means = mean + mean_rate * start
        shifts = torch.stack(
            (
                frame,
                frame + step_means * (h / 2) + mean_rate * (h * h / 8),
                frame + step_means * h + mean_rate * (h * h / 2),
            )
        )
        p_start, p_mid, p_end = solver._phases(shifts).unbind(0)
        a_forcing, b_forcing = QF * p_start, QF * p_mid
        out_forcing = f1F * p_start + f2x4F * p_mid + f3F * p_end
        forcing = torch.stack((a_forcing, b_forcing, 2 * b_forcing - a_forcing, out_forcing), dim=1)
        forcing = torch.fft.irfft(forcing, n=n_points, dim=-1)  # (n, 4, ..., N)
        for j in range(n):
            fa, fb, fc, fout = forcing[j].unbind(0)
            s0 = u * u
            a = torch.addmm(fa, torch.cat((u, s0), -1), stage)
            sa = a * a
            b = torch.addmm(fb, torch.cat((u, sa), -1), stage)
            sb = b * b
            c = torch.addmm(fc, torch.cat((a, sb, s0), -1), third)
            u = torch.addmm(fout, torch.cat((u, s0, sa, sb, c * c), -1), final)
        u = torch.fft.irfft(torch.fft.rfft(u, dim=-1) * p_end[-1].conj(), n=n_points, dim=-1)
        return u + (mean + mean_rate * (h * n))[..., None]

    solver.advance = advance
    return solver


def _cmul(c: tuple[torch.Tensor, torch.Tensor], z: torch.Tensor) -> torch.Tensor:
    """``c * z`` for ``c = (re, im)`` and ``z`` a (re, im) pair tensor ``(..., K, 2)``."""
    (cr, ci), zr, zi = c, z[..., 0], z[..., 1]
    return torch.stack((cr * zr - ci * zi, cr * zi + ci * zr), dim=-1)


def patch_compiled_dft(solver: KSSolver) -> KSSolver:
    """``torch.compile`` of one ETDRK4 step in real (re, im) arithmetic with the ``dft`` squares."""
    square_hat = dft_square(solver)
    E, E2, QG, negQG, f1G, f2G2, f3G = (
        (c.real.contiguous(), c.imag.contiguous())
        for c in (solver._E, solver._E2, solver._QG, solver._negQG, solver._f1G, solver._f2G2, solver._f3G)
    )

    def stage(w: torch.Tensor, p_mid: torch.Tensor, p_end: torch.Tensor, *forcing: torch.Tensor) -> torch.Tensor:
        QF, negQF, f1F, f2x4F, f3F = forcing  # every argument a (re, im) pair tensor (..., K, 2)
        pm, pe = (p_mid[..., 0], p_mid[..., 1]), (p_end[..., 0], p_end[..., 1])
        QF_mid = _cmul(pm, QF)
        w0 = square_hat(w)
        a = QF + _cmul(E2, w) + _cmul(QG, w0)
        wa = square_hat(a)
        b = QF_mid + _cmul(E2, w) + _cmul(QG, wa)
        wb = square_hat(b)
        c = negQF + 2 * QF_mid + _cmul(E2, a) + _cmul(negQG, w0 - 2 * wb)
        wc = square_hat(c)
        out = f1F + _cmul(E, w) + _cmul(pm, f2x4F) + _cmul(pe, f3F)
        out = out + _cmul(f1G, w0) + _cmul(f2G2, wa + wb) + _cmul(f3G, wc)
        return _cmul((pe[0], -pe[1]), out)

    compiled = torch.compile(stage, dynamic=False)

    def step_spectral(
        w: torch.Tensor, p_mid: torch.Tensor, p_end: torch.Tensor, forcing: tuple[torch.Tensor, ...]
    ) -> torch.Tensor:
        real = torch.view_as_real
        out = compiled(real(w), real(p_mid), real(p_end), *(real(f) for f in forcing))
        return torch.view_as_complex(out.contiguous())

    solver._step_spectral = step_spectral
    return solver


def patch_real_views(solver: KSSolver) -> KSSolver:
    """The stages on (re, im) views: ``E``, ``E2`` are real and the nonlinear factors imaginary, so their
    products are real multiply-adds (the imaginary ones on the swapped pair); the phases stay complex."""
    real, cplx = torch.view_as_real, torch.view_as_complex
    E, E2 = (c.real.contiguous()[:, None] for c in (solver._E, solver._E2))
    QG, negQG, f1G, f2G2, f3G = (
        torch.stack((-c.imag, c.imag), dim=-1).contiguous()  # i g (re, im) = g (-im, re)
        for c in (solver._QG, solver._negQG, solver._f1G, solver._f2G2, solver._f3G)
    )
    n_points = solver.n_points

    def square_hat_swapped(v: torch.Tensor) -> torch.Tensor:
        u = torch.fft.irfft(cplx(v), n=n_points, dim=-1)
        return real(torch.fft.rfft(u * u, dim=-1)).flip(-1)

    def step_spectral(
        w: torch.Tensor, p_mid: torch.Tensor, p_end: torch.Tensor, forcing: tuple[torch.Tensor, ...]
    ) -> torch.Tensor:
        QF, negQF, f1F, f2x4F, f3F = forcing
        QF_mid = p_mid * QF
        w = real(w)
        w0 = square_hat_swapped(w)
        a = torch.addcmul(torch.addcmul(real(QF), E2, w), QG, w0)
        wa = square_hat_swapped(a)
        b = torch.addcmul(torch.addcmul(real(QF_mid), E2, w), QG, wa)
        wb = square_hat_swapped(b)
        c = torch.addcmul(real(torch.add(negQF, QF_mid, alpha=2)), E2, a)
        wc = square_hat_swapped(torch.addcmul(c, negQG, torch.add(w0, wb, alpha=-2)))
        out = torch.addcmul(cplx(torch.addcmul(real(f1F), E, w)), p_mid, f2x4F)
        out = real(torch.addcmul(out, p_end, f3F))
        out = torch.addcmul(torch.addcmul(torch.addcmul(out, f1G, w0), f2G2, wa + wb), f3G, wc)
        return cplx(out) * p_end.conj()

    solver._step_spectral = step_spectral
    return solver


ROUTES: dict[str, Callable[[KSSolver], KSSolver]] = {
    "dft": patch_dft,
    "physical": patch_physical,
    "real_views": patch_real_views,
    "compiled_dft": patch_compiled_dft,
}


def rate(fn: Callable[[], object], seconds: float) -> float:
    calls, start = 0, time.perf_counter()
    while time.perf_counter() - start < seconds:
        fn()
        calls += 1
    return calls / (time.perf_counter() - start)


def main(argv: list[str] | None = None) -> int:
    parser = OneLineArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu")
    parser.add_argument("--batch-sizes", type=int, nargs="+", default=[1, 16, 256])
    parser.add_argument("--seconds", type=float, default=1.0, help="seconds per window")
    parser.add_argument("--repeats", type=int, default=3, help="alternating window pairs (best of each kept)")
    parser.add_argument("--check-steps", type=int, default=20)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--routes", nargs="+", choices=sorted(ROUTES), default=sorted(ROUTES))
    args = parser.parse_args(argv)
    if any(b < 1 for b in args.batch_sizes) or args.seconds <= 0 or args.repeats < 1:
        parser.error("--batch-sizes must be >= 1, --seconds > 0, --repeats >= 1")
    if args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available")
    torch.set_flush_denormal(True)
    torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    sync = torch.cuda.synchronize if device.type == "cuda" else (lambda: None)
    print("| route | batch | solver advance(2)/s | route advance(2)/s | ratio | max abs diff after check steps |")
    print("| --- | ---: | ---: | ---: | ---: | ---: |")
    for name in args.routes:
        patch = ROUTES[name]
        for batch in args.batch_sizes:
            base, route = KSSolver(device=device), patch(KSSolver(device=device))
            gen = torch.Generator().manual_seed(0)
            y = (torch.randn(batch, 64, generator=gen) * 1.5).to(device)
            a = (torch.rand(batch, 8, generator=gen) * 2 - 1).to(device)
            nu = torch.full((batch,), 0.2, device=device)
            with torch.no_grad():
                y = base.advance(y, torch.zeros_like(a), nu, 200)  # onto the attractor
                yb, yr = y, y
                for _ in range(args.check_steps):
                    yb, yr = base.advance(yb, a, nu, 2), route.advance(yr, a, nu, 2)
                diff = float((yb - yr).abs().max())
                rates = {"base": [], "route": []}
                for r in range(args.repeats):
                    order = (("base", base), ("route", route)) if r % 2 == 0 else (("route", route), ("base", base))
                    for label, solver in order:

                        def step(solver=solver, y=y, a=a, nu=nu):
                            solver.advance(y, a, nu, 2)
                            sync()

                        rates[label].append(rate(step, args.seconds))
            b, rt = max(rates["base"]), max(rates["route"])
            print(f"| {name} | {batch} | {b:,.0f} | {rt:,.0f} | {rt / b:.2f} | {diff:.2e} |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Prototypes of KS-solver speed routes that change the float rounding, measured against ``KSSolver``.

Not in ``hyperrl``: a study is running whose runs must stay reproducible with the code that made them,
so a route that changes any bit lands only after it. Each route is patched into a ``KSSolver`` here
and timed against the unpatched solver in alternating windows (same process, same load); the table
gives solver steps/s (``advance(y, a, nu, 2)``, the env's ``frame_skip``), the ratio, and the largest
difference from the unpatched solver after ``--check-steps`` steps (float32, chaotic: expect round-off
growth, not a bug).

Routes:
- ``dft``: the 64-point ``irfft``/``rfft`` pair of each stage's ``s^2`` as two real matmuls with
  precomputed DFT matrices (``(B, 2K) @ (2K, N)`` and ``(B, N) @ (N, 2K)``): no FFT plan, one GEMM each,
  tensor-core friendly on a GPU.

    python benchmarks/ks_routes.py                 # batches 1, 16, 256
    python benchmarks/ks_routes.py --device cuda
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Callable

import torch

from hyperrl.cli import OneLineArgumentParser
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


def patch_dft(solver: KSSolver) -> KSSolver:
    """Replace ``solver._square_hat`` by the DFT-matmul route."""
    forward, inverse = dft_matrices(solver.n_points, solver.dtype, solver.device)
    k_modes = solver.n_points // 2 + 1

    def square_hat(v: torch.Tensor) -> torch.Tensor:
        u = torch.view_as_real(v).flatten(-2) @ inverse
        return torch.view_as_complex((u * u @ forward).unflatten(-1, (k_modes, 2)))

    solver._square_hat = square_hat
    return solver


ROUTES: dict[str, Callable[[KSSolver], KSSolver]] = {"dft": patch_dft}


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
    for name, patch in ROUTES.items():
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

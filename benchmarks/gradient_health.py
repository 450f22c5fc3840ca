"""Gradient health of SHAC-style learning through the physics: the actor's gradient norm against the window h.

For each system (``gyre_param``, ``ks_param``, the reaction–diffusion example) and each seed, this builds the
env with ``make_env(env_cfg, batch_size=N, seed=seed)``, resets it (N sampled mu and initial states), builds a
seeded ``hyperrl.nets.MLPActor`` on ``z = [observation, params]`` and rolls ``h`` steps through the env's pure
``env.transition`` (not ``env.step``) from the reset state, with ``a = clip(actor(obs(state, k), params), -1, 1)``.
The loss is ``-mean_batch sum_t gamma^t r_t prod_{s<t} (1 - terminated_s)`` (gamma 0.99); its gradient with
respect to the actor's parameters is what a SHAC actor step would follow. Per (system, h, seed) it records the
total L2 norm of that gradient, whether it is finite, the loss and the wall time; per (system, h) the median
and 10th / 90th percentiles over the seeds, written to a CSV and plotted as log10 norm against log2 h.

The observation is the env's pure ``env.observe(state, k, params)``, which its ``"observation"`` is, bit for bit.

    PYTHONPATH=examples/reaction_diffusion OMP_NUM_THREADS=1 python benchmarks/gradient_health.py
    PYTHONPATH=examples/reaction_diffusion python benchmarks/gradient_health.py --systems gyre_param \\
        --windows 4 8 --seeds 2 --batch 4 --out /tmp/gh

Timings are wall times on one thread of a shared machine: compare rows of one run only.
"""

from __future__ import annotations

import argparse
import csv
import math
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tqdm import tqdm

from hyperrl.envs import make_env
from hyperrl.nets import MLPActor

ROOT = Path(__file__).resolve().parent.parent
CONFS = {
    "gyre_param": ROOT / "conf/env/gyre_param.yaml",
    "ks_param": ROOT / "conf/env/ks_param.yaml",
    "reaction_diffusion": ROOT / "examples/reaction_diffusion/conf/env/reaction_diffusion.yaml",
}
GAMMA = 0.99


def load_env_cfg(system: str) -> dict[str, Any]:
    """The env yaml without its Hydra ``defaults`` list (``make_env`` takes the plain keys)."""
    cfg = OmegaConf.to_container(OmegaConf.load(CONFS[system]))
    assert isinstance(cfg, dict)
    cfg.pop("defaults", None)
    return cfg


def measure(system: str, h: int, seed: int, batch: int, hidden: Sequence[int]) -> dict[str, Any]:
    """One (system, h, seed): the actor's gradient norm of the h-step discounted loss through the physics."""
    env = make_env(load_env_cfg(system), batch_size=batch, seed=seed)
    td = env.reset()
    state, params = env.state.detach(), td["params"].detach()
    # Seed the global generator for the actor's initialisation: torch 2.13 seeds it randomly per process.
    torch.manual_seed(seed)
    actor = MLPActor(in_dim=env.obs_dim + env.params_dim, action_dim=env.action_dim, hidden=tuple(hidden))
    start = time.perf_counter()
    alive = torch.ones(batch, dtype=state.dtype)
    ret = torch.zeros(batch, dtype=state.dtype)
    for k in range(h):
        # The clip the env's step applies to an action; tanh keeps it inside already, but do as the env does.
        action = actor(env.observe(state, k, params), params).clamp(-1.0, 1.0)
        out = env.transition(state, k, action, params)
        # The reward of the step that terminates still counts; none after it (running product of 1 - done).
        ret = ret + (GAMMA**k) * alive * out.reward
        alive = alive * (1.0 - out.terminated.to(state.dtype))
        state = out.next_state
    loss = -ret.mean()
    actor.zero_grad(set_to_none=True)
    loss.backward()
    grads = [p.grad.reshape(-1) for p in actor.parameters() if p.grad is not None]
    norm = float(torch.linalg.vector_norm(torch.cat(grads))) if grads else math.nan
    seconds = time.perf_counter() - start
    return {
        "system": system,
        "h": h,
        "seed": seed,
        "grad_norm": norm,
        "finite": bool(math.isfinite(norm)),
        "loss": float(loss.detach()),
        "seconds": seconds,
        "alive_frac": float(alive.mean()),
    }


def summarise(rows: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Per (system, h): median and 10th/90th percentiles over seeds (inf where a norm is not finite)."""
    out = []
    keys = sorted({(r["system"], r["h"]) for r in rows}, key=lambda k: (list(CONFS).index(k[0]), k[1]))
    for system, h in keys:
        group = [r for r in rows if r["system"] == system and r["h"] == h]
        # A NaN norm is a blown-up gradient: rank it as +inf so the percentiles show it rather than hide it.
        norms = np.array([r["grad_norm"] if r["finite"] else np.inf for r in group])
        losses = np.array([r["loss"] for r in group])
        # Interpolating between +inf and a finite value gives NaN: then take the nearest order statistic.
        method = "linear" if np.isfinite(norms).all() else "nearest"
        p10, p50, p90 = np.percentile(norms, [10, 50, 90], method=method)
        out.append(
            {
                "system": system,
                "h": h,
                "seeds": len(group),
                "finite_seeds": int(np.isfinite(norms).sum()),
                "grad_norm_median": float(p50),
                "grad_norm_p10": float(p10),
                "grad_norm_p90": float(p90),
                "loss_median": float(np.median(losses)),
                "seconds_total": float(sum(r["seconds"] for r in group)),
                "seconds_per_seed": float(np.mean([r["seconds"] for r in group])),
            }
        )
    # Local growth exponent d log(norm) / d log(h) from the previous window: a sum of h rewards whose gradients
    # each grow ~t through a benign system gives ~h^2 (exponent 2); well above 2 is the dynamics exploding.
    for prev, cur in zip(out, out[1:], strict=False):
        if prev["system"] == cur["system"]:
            ratio = cur["grad_norm_median"] / prev["grad_norm_median"]
            cur["growth_exponent"] = float(math.log(ratio) / math.log(cur["h"] / prev["h"]))
    for r in out:
        r.setdefault("growth_exponent", math.nan)
    return out


def plot(summary: list[dict[str, Any]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    systems = list(dict.fromkeys(r["system"] for r in summary))
    fig, axes = plt.subplots(1, len(systems), figsize=(4.2 * len(systems), 3.4), squeeze=False)
    for ax, system in zip(axes[0], systems, strict=True):
        rs = [r for r in summary if r["system"] == system]
        hs = np.array([r["h"] for r in rs])
        med, lo, hi = (
            np.log10(np.array([r[k] for r in rs])) for k in ("grad_norm_median", "grad_norm_p10", "grad_norm_p90")
        )
        ax.fill_between(hs, lo, hi, alpha=0.3, label="10-90th pct")
        ax.plot(hs, med, "o-", label="median")
        for r in rs:
            if r["finite_seeds"] < r["seeds"]:
                ax.annotate(f"{r['seeds'] - r['finite_seeds']} non-finite", (r["h"], ax.get_ylim()[1]), fontsize=7)
        ax.set_xscale("log", base=2)
        ax.set_xticks(hs, [str(h) for h in hs])
        ax.set_xlabel("window h")
        ax.set_ylabel("log10 ||grad actor||")
        ax.set_title(system)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def write_csv(rows: list[dict[str, Any]], path: Path) -> None:
    with path.open("w", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def main(argv: Sequence[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--systems", nargs="+", default=list(CONFS), choices=list(CONFS))
    parser.add_argument("--windows", nargs="+", type=int, default=[4, 8, 16, 32, 64, 128])
    parser.add_argument("--seeds", type=int, default=8, help="seeds 0..n-1 (initial states, mu, actor init)")
    parser.add_argument("--batch", type=int, default=16, help="envs of sampled mu per seed")
    parser.add_argument("--hidden", nargs="+", type=int, default=[256, 256], help="MLPActor hidden widths")
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--out", type=Path, default=ROOT / "docs/results/cpu-quick/shac/gradient-health")
    args = parser.parse_args(argv)
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)

    rows: list[dict[str, Any]] = []
    jobs = [(s, h, seed) for s in args.systems for h in args.windows for seed in range(args.seeds)]
    for system, h, seed in tqdm(jobs, desc="gradient health"):
        rows.append(measure(system, h, seed, args.batch, args.hidden))
    write_csv(rows, args.out / "per_seed.csv")
    summary = summarise(rows)
    write_csv(summary, args.out / "gradient_health.csv")
    plot(summary, args.out / "gradient_health.png")
    print(
        f"{'system':20s} {'h':>4s} {'median':>10s} {'p10':>10s} {'p90':>10s} {'finite':>6s} {'s/seed':>7s} {'expo':>5s}"
    )
    for r in summary:
        print(
            f"{r['system']:20s} {r['h']:4d} {r['grad_norm_median']:10.3e} {r['grad_norm_p10']:10.3e} "
            f"{r['grad_norm_p90']:10.3e} {r['finite_seeds']:>3d}/{r['seeds']:<2d} "
            f"{r['seconds_per_seed']:7.3f} {r['growth_exponent']:5.2f}"
        )


if __name__ == "__main__":
    main()

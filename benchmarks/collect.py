"""Collection throughput: the training ``Collector`` against a bare ``env.step`` loop, per agent and ``n_envs``.

The collector is the trainer's (``hyperrl.training.collection.make_collector``): the bare env,
the agent's ``exploration_policy`` (``hyperrl.agents.build_agent``, the agent's default widths, i.e.
the paper's), ``frames_per_batch = n_envs * max_steps`` and conf/config.yaml's
``collector.reset_at_each_iter`` (``--other-mode`` also times the other one): one collection is
``n_envs`` whole episodes, reset (KS burn-in included) and all. The bare loop does the
same work without a policy or a collector: ``env.reset()`` then ``max_steps`` calls of ``env.step`` with
uniform random actions. The two are timed in alternating windows (bare, collector, bare, ...), so
that the drifting load of a shared machine hits both; the best window of each is kept.

It also measures what bounds the hypernetwork actor at batch 1 (forward calls/s of the exploration
policy alone, the bytes of hypernetwork weights each forward reads, and the bandwidth that implies
against a plain ``mv`` over a matrix of the same size), and, with ``--compile``, the collector's
``compile_policy=True`` (its compile time is reported apart).

    python benchmarks/collect.py                  # ks_param and gyre_param, td3 and hyperl, n_envs 1 10 100
    python benchmarks/collect.py --quick          # smoke run (short episodes, n_envs 1 and 10)
    python benchmarks/collect.py --compile        # + compile_policy rows
    python benchmarks/collect.py --agents td3 --systems ks_param --n-envs 1 --repeats 5 --other-mode
    python benchmarks/collect.py --agents hyperl --n-envs 1 10 --precisions fp32 bf16 bf16-matmul

The last line is ``collector_efficiency_n1: <x>``: the td3 collector's frames/s at ``n_envs = 1`` over
the bare loop's, in the trainer's collection mode, the lower of the systems measured.
"""

from __future__ import annotations

import argparse
import math
import os
import platform
import sys
import time
from collections.abc import Callable
from pathlib import Path

import torch
from omegaconf import OmegaConf
from torchrl.collectors import Collector

from hyperrl.agents import AGENTS, build_agent
from hyperrl.common.cli import OneLineArgumentParser
from hyperrl.envs import make_env
from hyperrl.envs.base import ParametricEnv
from hyperrl.nets.precision import PRECISIONS
from hyperrl.training.collection import make_collector, reset_if_mid_episode

CONF = Path(__file__).resolve().parents[1] / "conf" / "env"
# What ``python train.py`` collects with (``collector.reset_at_each_iter`` in conf/config.yaml).
TRAINER_RESET_AT_EACH_ITER = bool(OmegaConf.load(CONF.parent / "config.yaml").collector.reset_at_each_iter)
EFFICIENCY_AGENT = "td3"


def env_config(name: str) -> dict:
    """``conf/env/<name>.yaml`` without its Hydra ``defaults`` list."""
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / f"{name}.yaml"))
    cfg.pop("defaults", None)
    return cfg


def new_env(name: str, n_envs: int, max_steps: int | None, device: torch.device, seed: int) -> ParametricEnv:
    return make_env(env_config(name), batch_size=n_envs, seed=seed, device=device, max_steps=max_steps)


def _sync(device: torch.device) -> None:
    if device.type == "cuda":
        torch.cuda.synchronize(device)


class Timed:
    """A named piece of work that processes ``frames`` frames per call, and the rates of its timed windows."""

    def __init__(self, name: str, run: Callable[[], None], frames: int) -> None:
        self.name, self.run, self.frames, self.rates = name, run, frames, []

    @property
    def best(self) -> float:
        return max(self.rates) if self.rates else math.nan


def time_alternating(items: list[Timed], min_time: float, repeats: int, device: torch.device) -> None:
    """``repeats`` rounds; each round runs every item (order reversed every other round) for >= ``min_time`` s."""
    for r in range(repeats):
        for item in items if r % 2 == 0 else items[::-1]:
            frames, start = 0, time.perf_counter()
            while True:
                item.run()
                _sync(device)
                frames += item.frames
                elapsed = time.perf_counter() - start
                if elapsed >= min_time:
                    break
            item.rates.append(frames / elapsed)


def bare_loop(env: ParametricEnv, seed: int) -> Callable[[], None]:
    """One episode of every env: reset, then ``max_steps`` random-action ``env.step`` calls."""
    gen = torch.Generator(device=env.device).manual_seed(seed)
    shape = env.action_spec.shape

    def run() -> None:
        with torch.no_grad():
            td = env.reset()
            for _ in range(env.max_steps):
                td["action"] = torch.rand(shape, generator=gen, device=env.device) * 2 - 1
                td = env.step(td)["next"]

    return run


def collector_run(
    env: ParametricEnv, policy, reset_at_each_iter: bool, **options
) -> tuple[Collector, Callable[[], None]]:
    """The trainer's collector over ``env`` (``options``: more ``Collector`` keywords) and one iteration of it.

    As in the trainer, without ``reset_at_each_iter`` an iteration that would start with an env
    mid-episode is reset.
    """
    frames = env.n_envs * env.max_steps
    collector = make_collector(env, policy, frames, reset_at_each_iter=reset_at_each_iter, **options)
    iterator = iter(collector)

    def run() -> None:
        data = next(iterator)
        if not reset_at_each_iter:
            reset_if_mid_episode(collector, data)

    return collector, run


def hypernet_bytes(policy: torch.nn.Module) -> tuple[int, int]:
    """(bytes of all parameters, bytes of the parameters of hypernetwork heads) of ``policy``."""
    total = heads = 0
    for name, p in policy.named_parameters():
        nbytes = p.numel() * p.element_size()
        total += nbytes
        if "head" in name or "hyper" in name:
            heads += nbytes
    return total, heads


def actor_bound(agent_name: str, system: str, device: torch.device, args: argparse.Namespace) -> str:
    """Forward calls/s of the exploration policy at batch 1, and the weight-read bandwidth that implies."""
    env = new_env(system, 1, args.max_steps, device, args.seed)
    agent = build_agent(agent_name, env, device=device)
    td = env.reset()
    policy = agent.exploration_policy
    total_bytes, _ = hypernet_bytes(policy)
    with torch.no_grad():
        forward = Timed("policy forward", lambda: policy(td.clone(False)), 1)
        # A matrix-vector product over as many float32 weights as the policy holds: the memory-bound floor.
        n = max(1, total_bytes // 4)
        rows = max(1, int(math.sqrt(n)))
        matrix = torch.randn(rows, n // rows, device=device)
        vector = torch.randn(n // rows, device=device)
        mv = Timed("mv", lambda: torch.mv(matrix, vector), 1)
        for item in (forward, mv):
            item.run()
        time_alternating([forward, mv], args.min_time, args.repeats, device)
    bandwidth = total_bytes * forward.best / 1e9
    mv_bandwidth = matrix.numel() * 4 * mv.best / 1e9
    return (
        f"{agent_name} {system} batch 1: {forward.best:,.0f} policy forwards/s, {total_bytes / 1e6:.1f} MB of "
        f"weights per forward -> {bandwidth:.2f} GB/s; a plain mv over as many weights: {mv.best:,.0f}/s, "
        f"{mv_bandwidth:.2f} GB/s; the forward reaches {100 * bandwidth / mv_bandwidth:.0f}% of the mv bound"
    )


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = OneLineArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="cpu", help="cpu, cuda[:i] or auto (cuda if available)")
    parser.add_argument("--systems", nargs="+", default=["ks_param", "gyre_param"], help="conf/env names")
    parser.add_argument("--agents", nargs="+", default=["td3", "hyperl"], help="keys of hyperrl.agents.AGENTS")
    parser.add_argument("--n-envs", type=int, nargs="+", default=[1, 10, 100])
    parser.add_argument("--max-steps", type=int, default=None, help="episode length (default: the env config's)")
    parser.add_argument("--min-time", type=float, default=2.0, help="seconds per timing window (at least)")
    parser.add_argument("--repeats", type=int, default=3, help="windows per item (best is kept)")
    parser.add_argument("--threads", type=int, default=1, help="torch.set_num_threads (default 1, as train.py)")
    parser.add_argument("--compile", action="store_true", help="also time the collector with compile_policy=True")
    parser.add_argument(
        "--other-mode",
        action="store_true",
        help="also time the collection mode that conf/config.yaml does not pick (collector.reset_at_each_iter)",
    )
    parser.add_argument(
        "--precisions",
        nargs="+",
        choices=PRECISIONS,
        default=["fp32"],
        help="the networks' precision (hyperrl.nets.precision); each one a collector of its own, labelled agent[p]",
    )
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="smoke run: 50-step episodes, n_envs 1 and 10")
    args = parser.parse_args(argv)
    unknown = sorted(set(args.agents) - set(AGENTS))
    if unknown:
        parser.error(f"unknown agents {unknown}; choose from {sorted(AGENTS)}")
    missing = [s for s in args.systems if not (CONF / f"{s}.yaml").is_file()]
    if missing:
        parser.error(f"unknown systems {missing}; choose from {sorted(p.stem for p in CONF.glob('*.yaml'))}")
    if any(n < 1 for n in args.n_envs) or (args.max_steps is not None and args.max_steps < 1):
        parser.error("--n-envs and --max-steps must be >= 1")
    if args.min_time <= 0 or args.repeats < 1 or args.threads < 0:
        parser.error("--min-time must be > 0, --repeats >= 1 and --threads >= 0")
    if args.device != "auto" and args.device.startswith("cuda") and not torch.cuda.is_available():
        parser.error(f"--device {args.device}: CUDA is not available")
    if args.quick:
        args.max_steps = args.max_steps or 50
        args.n_envs = [n for n in args.n_envs if n <= 10] or [1]
        args.min_time, args.repeats = 0.3, 2
    return args


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    torch.set_flush_denormal(True)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(("cuda" if torch.cuda.is_available() else "cpu") if args.device == "auto" else args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu"
    print(
        f"device: {device} ({name}); torch {torch.__version__}; threads {torch.get_num_threads()}; "
        f"cpu cores {os.cpu_count()}; load average {os.getloadavg()[0]:.1f}",
        flush=True,
    )
    wall = time.perf_counter()
    rows: list[tuple[str, str, int, str, float, float]] = []
    efficiency: dict[str, float] = {}
    for system in args.systems:
        for n_envs in args.n_envs:
            env_bare = new_env(system, n_envs, args.max_steps, device, args.seed)
            bare = Timed("bare", bare_loop(env_bare, args.seed), env_bare.n_envs * env_bare.max_steps)
            items, collectors = [bare], []
            for agent_name in args.agents:
                mode = TRAINER_RESET_AT_EACH_ITER
                variants = [("" if p == "fp32" else f"[{p}]", mode, {}, p) for p in args.precisions]
                if args.compile:
                    variants.append((" compile_policy", mode, {"compile_policy": True}, "fp32"))
                if args.other_mode:
                    # Without reset_at_each_iter, the collector's own reset of the envs that end at the last
                    # frame starts the next collection: a KS collection burns in once instead of twice.
                    variants.append((f" reset_at_each_iter={not mode}", not mode, {}, "fp32"))
                for label, reset_at_each_iter, options, precision in variants:
                    env = new_env(system, n_envs, args.max_steps, device, args.seed)
                    agent = build_agent(agent_name, env, device=device, precision=precision)
                    collector, run = collector_run(env, agent.exploration_policy, reset_at_each_iter, **options)
                    start = time.perf_counter()
                    run()  # warm-up: first reset, lazy buffers, compilation
                    _sync(device)
                    warm = time.perf_counter() - start
                    if label:
                        print(f"  [{system} n_envs={n_envs}] {agent_name}{label}: first collection {warm:.1f} s")
                    items.append(Timed(agent_name + label, run, env.n_envs * env.max_steps))
                    collectors.append(collector)
            bare.run()
            time_alternating(items, args.min_time, args.repeats, device)
            for item in items[1:]:
                rows.append((system, item.name, n_envs, "", item.best, bare.best))
                print(
                    f"[{system} n_envs={n_envs}] {item.name}: {item.best:,.0f} frames/s; bare loop "
                    f"{bare.best:,.0f} frames/s; efficiency {item.best / bare.best:.3f} "
                    f"[{time.perf_counter() - wall:.0f} s]",
                    flush=True,
                )
                if item.name == EFFICIENCY_AGENT and n_envs == 1:
                    efficiency[system] = item.best / bare.best
            for collector in collectors:
                collector.shutdown()

    print("\n## what bounds the actor at batch 1\n")
    for agent_name in args.agents:
        print("- " + actor_bound(agent_name, args.systems[0], device, args), flush=True)

    print("\n| system | agent | n_envs | collector frames/s | bare env.step frames/s | efficiency |")
    print("| --- | --- | ---: | ---: | ---: | ---: |")
    for system, agent_name, n_envs, _, ours, bare_rate in rows:
        print(f"| {system} | {agent_name} | {n_envs} | {ours:,.0f} | {bare_rate:,.0f} | {ours / bare_rate:.3f} |")
    print(f"\nwall time {time.perf_counter() - wall:.0f} s; load average {os.getloadavg()[0]:.1f}")
    if efficiency:
        per = ", ".join(f"{s} {e:.3f}" for s, e in efficiency.items())
        print(f"collector_efficiency_n1 is {EFFICIENCY_AGENT}'s, the minimum over systems ({per})")
        print(f"collector_efficiency_n1: {min(efficiency.values()):.3f}")
    else:
        print(f"collector_efficiency_n1: n/a (needs --agents {EFFICIENCY_AGENT} and --n-envs 1)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

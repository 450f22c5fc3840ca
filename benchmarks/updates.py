"""TD3 gradient updates per second: ``hyperrl``'s update step against plain PyTorch, for every agent.

For each agent of :data:`hyperrl.agents.AGENTS` on the gyre dimensions (obs 3, params 4, action 2) and
the KS dimensions (obs 8, params 2, action 8), this times

- ``hyperrl``: the project's own update, ``hyperrl.agents.base.Agent.update(agent, agent.optimizers(), batch,
  update_actor)`` (TensorDict + ``TD3Loss`` + ``SoftUpdate``), and
- plain torch: ``benchmarks/plain_td3.py``, Fujimoto-style TD3 in plain PyTorch for the *same*
  ``nn.Module`` classes, started from copies of the agent's weights,

on one fixed replay batch of 256 transitions (collected once from the env, outside the timing), with
policy delay 2: updates come in cycles of one critic-only update and one critic + actor + target
update, and only whole cycles are timed. The two implementations are timed in alternating windows
(A B, B A, A B, ...) of ``--seconds`` each, so that drifting load on a shared machine hits both; the
table reports the median updates/s of each and the median of the per-window-pair ratios.

It also reports

- FLOPs of one update (``torch.utils.flop_counter.FlopCounterMode``: matmul-like ops only) and the
  achieved GFLOP/s against a measured dense float32 matmul peak of the same device;
- settings, each timed in alternating windows against the alternatives: ``deactivate_vmap`` True
  vs False (``hyperl``, ``td3``), ``torch.bmm`` vs ``torch.einsum`` in the hypernetwork main net
  (monkeypatched here, ``hyperrl`` is not edited), Adam's for-loop / ``foreach`` / ``fused``
  implementations, TorchRL's own ``TD3Loss`` methods and ``SoftUpdate`` against the project's bound
  networks and single ``torch._foreach_lerp_`` target update, and with ``--compile`` the networks under
  ``torch.compile``;
- with ``--profile`` (or automatically when a ``hyperl`` ratio is below 0.9, except with ``--quick``) a
  per-phase breakdown of both updates and the top operators of ``torch.profiler``.

``--adam fused`` and ``--malloc-tune`` (glibc ``mallopt``, process-wide) change the main table for both
implementations, to see how much of the gap they close.

Before timing it checks that, with identical weights, batch and the target policy noise off, the plain
implementation's critic and actor losses equal ``agent.loss.value_loss`` / ``agent.loss.actor_loss``,
before and after two update cycles (so Adam and the target update agree too), and that the einsum
variant and TorchRL's own loss path compute the same losses. At start-up the check runs at a small embedding
(64 64 64; it tests the machinery, not the widths); ``--check`` runs only the check, at ``--embedding``.

    python benchmarks/updates.py                      # paper widths (embedding 256 512 1024), ~5 min
    python benchmarks/updates.py --quick              # embedding 64 64 64, short windows (< 1 min)
    python benchmarks/updates.py --threads 1          # stable numbers when other processes share the cores
    python benchmarks/updates.py --agents hyperl td3 --embedding 64 64 64 --seconds 0.5
    python benchmarks/updates.py --check              # equivalence check only
    python benchmarks/updates.py --compile --profile  # also torch.compile and the profiler
    python benchmarks/updates.py --agents hyperl td3 --no-settings --adam fused --malloc-tune
    python benchmarks/updates.py --precision --threads 1 # fp32 vs bf16 vs bf16-matmul (hyperrl.nets.precision)
    python benchmarks/updates.py --precision --profile --agents hyperl --systems gyre  # + where the time goes

The last line is ``ratio_vs_plain_torch: <x>``: ``hyperl``'s hyperrl/plain ratio, the minimum over the
systems measured.

``--precision`` times instead the project's update in each precision of :mod:`hyperrl.nets.precision`
(``hyperl`` at the paper's and the quick protocol's widths, ``td3`` at its own), alternating windows in one
run, next to a dense matmul in float32 and bfloat16 and the CPU's bf16 instruction sets; its last line is
``bf16_speedup_hyperl: <x>``: the best bf16 mode's updates/s over fp32's for ``hyperl`` at the paper's
widths, the lower of the systems measured.
"""

from __future__ import annotations

import argparse
import contextlib
import os
import platform
import statistics
import sys
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch.utils.flop_counter import FlopCounterMode
from torchrl.objectives import SoftUpdate

sys.path.insert(0, str(Path(__file__).resolve().parent))

from plain_td3 import PlainTD3, batch_tensors  # noqa: E402

from hyperrl.agents import AGENTS, Agent, Optimizers, build_agent  # noqa: E402
from hyperrl.envs import GyreEnv, KSEnv  # noqa: E402
from hyperrl.envs.base import ParametricEnv  # noqa: E402
from hyperrl.nets.hyper import PAPER_EMBEDDING, HyperMainNet  # noqa: E402
from hyperrl.nets.precision import PRECISIONS, precision_scope  # noqa: E402
from hyperrl.training.collection import BUFFER_KEYS  # noqa: E402

SYSTEMS = ("gyre", "ks")
ADAM: dict[str, dict[str, bool]] = {"default": {}, "foreach": {"foreach": True}, "fused": {"fused": True}}
BATCH = 256
RATIO_AGENT = "hyperl"
TARGET_RATIO = 0.9
CHECK_EMBEDDING = [64, 64, 64]
SETTING_GROUPS = ("vmap", "einsum", "adam", "torchrl_path", "compile")


# ---------------------------------------------------------------------------- set-up
def tune_malloc() -> str:
    """Stop glibc from returning large freed blocks to the OS (``mallopt``), so big temporaries are reused.

    By default glibc serves every allocation above its mmap threshold (dynamic, at most 32 MiB) with a
    fresh ``mmap`` and unmaps it on free, so each such temporary costs a page fault per 4 KiB page. At the
    paper's widths the critic's stacked first-layer weight head on KS (2 x 1024 x 4608 float32, 37.7 MB)
    is above that bound.
    """
    import ctypes
    import ctypes.util

    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6")
        m_trim_threshold, m_mmap_threshold = -1, -3
        ok = libc.mallopt(m_mmap_threshold, 1 << 30) == 1 and libc.mallopt(m_trim_threshold, 1 << 31) == 1
    except (OSError, AttributeError) as err:
        return f"malloc tuning unavailable ({err})"
    return "mallopt(M_MMAP_THRESHOLD=1 GiB, M_TRIM_THRESHOLD=2 GiB): " + ("ok" if ok else "refused")


def resolve(device: str) -> torch.device:
    """``auto`` is ``cuda`` when available, else ``cpu``."""
    if device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    return torch.device(device)


def sync(device: torch.device) -> None:
    """Wait for the device (a no-op on CPU)."""
    if device.type == "cuda":
        torch.cuda.synchronize(device)


def make_env(system: str, batch: int, device: torch.device, seed: int) -> ParametricEnv:
    """``GyreEnv`` or ``KSEnv(burn_in=1.0)`` of ``batch`` envs with parameter ranges (so ``params`` vary)."""
    if system == "ks":
        return KSEnv(nu_range=(-0.25, 0.25), burn_in=1.0, batch_size=[batch], device=device, seed=seed)
    return GyreEnv(A_range=(0.1, 0.4), omega_range=(0.6, 3.1), batch_size=[batch], device=device, seed=seed)


def env_dims(env: ParametricEnv) -> tuple[int, int, int]:
    """``(obs_dim, params_dim, action_dim)``."""
    spec = env.observation_spec
    return spec["observation"].shape[-1], spec["params"].shape[-1], env.action_spec_unbatched.shape[-1]


def replay_batch(system: str, device: torch.device, seed: int) -> TensorDictBase:
    """256 real transitions (random actions, 4 steps in) with the trainer's ``BUFFER_KEYS``."""
    env = make_env(system, BATCH, device, seed)
    torch.manual_seed(seed)
    rollout = env.rollout(4, break_when_any_done=False)
    return rollout[:, -1].select(*BUFFER_KEYS).clone()


def agent_overrides(name: str, args: argparse.Namespace, **extra: Any) -> dict[str, Any]:
    """Config overrides: the ``--embedding`` widths for hypernetwork agents, plus ``extra``."""
    overrides: dict[str, Any] = dict(extra)
    if AGENTS[name].arch == "hyper":
        overrides["embedding"] = list(args.embedding)
    return overrides


def new_agent(
    name: str,
    env: ParametricEnv,
    args: argparse.Namespace,
    device: torch.device,
    precision: str = "fp32",
    **extra: Any,
) -> Agent:
    """``build_agent(name, env, overrides)`` with the global seed reset, so every copy starts alike."""
    torch.manual_seed(args.seed)
    return build_agent(name, env, agent_overrides(name, args, **extra), device=device, precision=precision)


def hyperrl_cycle(
    agent: Agent, optimizers: Sequence[torch.optim.Optimizer], batch: TensorDictBase
) -> Callable[[], None]:
    """One policy-delay cycle of the project's update step: ``delay`` updates, the last with the actor."""
    delay = int(agent.config.policy_delay)

    def cycle() -> None:
        for k in range(1, delay + 1):
            agent.update(optimizers, batch, k % delay == 0)

    return cycle


def plain_cycle(plain: PlainTD3, b: dict[str, torch.Tensor], delay: int) -> Callable[[], None]:
    """One policy-delay cycle of :class:`PlainTD3`."""

    def cycle() -> None:
        for k in range(1, delay + 1):
            plain.update(b, k % delay == 0)

    return cycle


def adam_optimizers(agent: Agent, **kwargs: Any) -> Optimizers:
    """``agent.optimizers()`` with extra Adam keywords (``foreach=True`` / ``fused=True``)."""
    actor_params = list(agent.loss.actor_network_params.flatten_keys().values())
    critic_params = list(agent.loss.qvalue_network_params.flatten_keys().values())
    return Optimizers(
        actor=torch.optim.Adam(actor_params, lr=agent.config.actor_lr, **kwargs),
        critic=torch.optim.Adam(critic_params, lr=agent.config.critic_lr, **kwargs),
    )


# ---------------------------------------------------------------------------- bmm vs einsum
def _einsum_forward(self: HyperMainNet, context: torch.Tensor, main_input: torch.Tensor) -> torch.Tensor:
    """``HyperMainNet.forward`` with ``torch.einsum`` instead of ``torch.bmm`` for the per-sample products."""
    batch = context.shape[:-1]
    context = context.reshape(-1, context.shape[-1])
    v = main_input.reshape(-1, main_input.shape[-1])
    p = self.generate(context)
    x = torch.relu((1 + p["g1"]) * torch.einsum("bi,bio->bo", v, p["W1"]) + p["b1"])
    out = (1 + p["g2"]) * torch.einsum("bh,bho->bo", x, p["W2"]) + p["b2"]
    if self.output_activation == "tanh":
        out = torch.tanh(out)
    return out.reshape(*batch, out.shape[-1])


@contextlib.contextmanager
def einsum_main_net() -> Iterator[None]:
    """Temporarily route every ``HyperMainNet`` through :func:`_einsum_forward`."""
    original = HyperMainNet.forward
    HyperMainNet.forward = _einsum_forward  # type: ignore[method-assign]
    try:
        yield
    finally:
        HyperMainNet.forward = original  # type: ignore[method-assign]


# ---------------------------------------------------------------------------- TorchRL's own path
def torchrl_path(agent: Agent) -> Agent:
    """Send a built agent through ``TD3Loss``'s own ``value_loss``/``actor_loss`` and TorchRL's ``SoftUpdate``.

    What the project ran before its loss bound the networks to their parameters and its target update
    became one ``_foreach_lerp_`` (same losses bit for bit, ``tests/test_td3_reproducible.py``): timed
    against the project's update, it shows what those two changes are worth.
    """
    agent.loss.bind_networks = False
    agent.target_updater = SoftUpdate(agent.loss, tau=float(agent.config.tau))
    return agent


# ---------------------------------------------------------------------------- timing
@dataclass
class Candidate:
    """Something to time: ``cycle()`` runs ``updates_per_cycle`` updates, inside ``context()``."""

    label: str
    cycle: Callable[[], None]
    updates_per_cycle: int
    context: Callable[[], contextlib.AbstractContextManager[Any]] = contextlib.nullcontext
    rates: list[float] = field(default_factory=list)

    @property
    def median(self) -> float:
        return statistics.median(self.rates)


def warm_up(candidates: Sequence[Candidate], cycles: int, device: torch.device) -> None:
    """Run ``cycles`` untimed cycles of each candidate."""
    for c in candidates:
        with c.context():
            for _ in range(cycles):
                c.cycle()
        sync(device)


def time_interleaved(candidates: Sequence[Candidate], seconds: float, repeats: int, device: torch.device) -> None:
    """Fill each candidate's ``rates`` (updates/s) with ``repeats`` windows, the order reversed every repeat.

    A window runs whole cycles until at least ``seconds`` have passed (at least one cycle).
    """
    for r in range(repeats):
        order = candidates if r % 2 == 0 else list(reversed(candidates))
        for c in order:
            with c.context():
                sync(device)
                n = 0
                start = time.perf_counter()
                while True:
                    c.cycle()
                    n += 1
                    sync(device)
                    elapsed = time.perf_counter() - start
                    if elapsed >= seconds:
                        break
            c.rates.append(n * c.updates_per_cycle / elapsed)


def paired_ratio(a: Candidate, b: Candidate) -> float:
    """Median over windows of ``rate_a / rate_b`` (windows of the same repeat are adjacent in time)."""
    return statistics.median(x / y for x, y in zip(a.rates, b.rates, strict=True))


def flops_per_update(candidate: Candidate) -> float:
    """FLOPs of one update (mean over one cycle), as counted by ``FlopCounterMode`` (matmul-like ops)."""
    with candidate.context(), FlopCounterMode(display=False) as counter:
        candidate.cycle()
    return counter.get_total_flops() / candidate.updates_per_cycle


def matmul_peak(device: torch.device, sizes: Sequence[int], seconds: float) -> dict[int, float]:
    """Dense float32 ``n x n`` matmul GFLOP/s for each ``n``: the best of a few windows of ``seconds / 3``."""
    result = {}
    for n in sizes:
        a = torch.randn(n, n, device=device)
        b = torch.randn(n, n, device=device)
        out = torch.empty(n, n, device=device)
        for _ in range(2):
            torch.mm(a, b, out=out)
        sync(device)
        best = 0.0
        for _ in range(3):
            k = 0
            start = time.perf_counter()
            while True:
                torch.mm(a, b, out=out)
                k += 1
                sync(device)
                elapsed = time.perf_counter() - start
                if elapsed >= seconds / 3:
                    break
            best = max(best, 2.0 * n**3 * k / elapsed / 1e9)
        result[n] = best
    return result


# ---------------------------------------------------------------------------- equivalence check
def check_equivalence(
    name: str, system: str, env: ParametricEnv, batch: TensorDictBase, args: argparse.Namespace, device: torch.device
) -> tuple[bool, str]:
    """Losses of ``PlainTD3`` vs ``agent.loss`` with identical weights and no target noise, before/after 2 cycles."""
    agent = new_agent(name, env, args, device, policy_noise=0.0)
    plain = PlainTD3.from_agent(agent, env_dims(env))
    b = batch_tensors(batch)
    optimizers = agent.optimizers()
    delay = int(agent.config.policy_delay)
    worst = 0.0
    rows = []
    for stage in range(3):
        if stage:
            hyperrl_cycle(agent, optimizers, batch)()
            plain_cycle(plain, b, delay)()
        with torch.no_grad():
            pairs = {
                "critic": (agent.loss.value_loss(batch)[0], plain.critic_loss(b)),
                "actor": (agent.loss.actor_loss(batch)[0], plain.actor_loss(b)),
            }
        for what, (ours, ref) in pairs.items():
            err = abs(float(ours) - float(ref)) / max(abs(float(ref)), 1e-3)
            worst = max(worst, err)
            rows.append(f"{what}[{2 * stage} updates] {float(ours):.7g} vs {float(ref):.7g}")
    if AGENTS[name].arch == "hyper":  # the einsum variant timed under "settings" computes the same
        with torch.no_grad():
            bmm = agent.loss.value_loss(batch)[0], agent.loss.actor_loss(batch)[0]
            with einsum_main_net():
                ein = agent.loss.value_loss(batch)[0], agent.loss.actor_loss(batch)[0]
        err = max(abs(float(x) - float(y)) / max(abs(float(x)), 1e-3) for x, y in zip(bmm, ein, strict=True))
        worst = max(worst, err)
        rows.append(f"einsum vs bmm rel err {err:.1e}")
    project, reference = (new_agent(name, env, args, device, policy_noise=0.0) for _ in range(2))
    torchrl_path(reference)
    project_cycle = hyperrl_cycle(project, project.optimizers(), batch)
    reference_cycle = hyperrl_cycle(reference, reference.optimizers(), batch)
    for stage in range(2):
        if stage:
            project_cycle()
            reference_cycle()
        with torch.no_grad():
            x, y = float(project.loss.value_loss(batch)[0]), float(reference.loss.value_loss(batch)[0])
        err = abs(x - y) / max(abs(y), 1e-3)
        worst = max(worst, err)
    rows.append(f"TorchRL path vs project rel err {err:.1e}")
    ok = worst <= args.check_rtol
    return ok, f"max rel err {worst:.1e} ({'; '.join(rows[:2])}; ...; {'; '.join(rows[-2:])})"


# ---------------------------------------------------------------------------- profile / breakdown
def phase_times_hyperrl(agent: Agent, optimizers: Sequence[torch.optim.Optimizer], batch: TensorDictBase) -> dict:
    """Seconds per phase of one actor update of ``hyperrl.agents.base.Agent.update`` (same calls, timed)."""
    actor_opt, critic_opt = optimizers
    t = [time.perf_counter()]
    loss, _ = agent.loss.value_loss(batch)
    t.append(time.perf_counter())
    critic_opt.zero_grad(set_to_none=True)
    loss.backward()
    t.append(time.perf_counter())
    critic_opt.step()
    t.append(time.perf_counter())
    loss, _ = agent.loss.actor_loss(batch)
    t.append(time.perf_counter())
    actor_opt.zero_grad(set_to_none=True)
    loss.backward()
    t.append(time.perf_counter())
    actor_opt.step()
    t.append(time.perf_counter())
    agent.target_updater.step()
    t.append(time.perf_counter())
    return dict(zip(PHASES, (t[i + 1] - t[i] for i in range(len(PHASES))), strict=True))


def phase_times_plain(plain: PlainTD3, b: dict[str, torch.Tensor]) -> dict:
    """Seconds per phase of one actor update of :meth:`PlainTD3.update` (same calls, timed)."""
    t = [time.perf_counter()]
    loss = plain.critic_loss(b)
    t.append(time.perf_counter())
    plain.critic_optimizer.zero_grad(set_to_none=True)
    loss.backward()
    t.append(time.perf_counter())
    plain.critic_optimizer.step()
    t.append(time.perf_counter())
    plain.critics[0].requires_grad_(False)
    loss = plain.actor_loss(b)
    t.append(time.perf_counter())
    plain.actor_optimizer.zero_grad(set_to_none=True)
    loss.backward()
    t.append(time.perf_counter())
    plain.actor_optimizer.step()
    plain.critics[0].requires_grad_(True)
    t.append(time.perf_counter())
    plain.soft_update()
    t.append(time.perf_counter())
    return dict(zip(PHASES, (t[i + 1] - t[i] for i in range(len(PHASES))), strict=True))


PHASES = ("critic loss", "critic backward", "critic Adam", "actor loss", "actor backward", "actor Adam", "target")


def breakdown(
    name: str, system: str, env: ParametricEnv, batch: TensorDictBase, args: argparse.Namespace, device: torch.device
) -> None:
    """Print the per-phase median times of both implementations and the profiler's top operators."""
    agent = new_agent(name, env, args, device)
    optimizers = agent.optimizers()
    plain = PlainTD3.from_agent(agent, env_dims(env))
    b = batch_tensors(batch)
    for _ in range(2):
        phase_times_hyperrl(agent, optimizers, batch)
        phase_times_plain(plain, b)
    ours: list[dict] = []
    ref: list[dict] = []
    deadline = time.perf_counter() + max(2.0, 4 * args.seconds)
    while time.perf_counter() < deadline or len(ours) < 3:
        ours.append(phase_times_hyperrl(agent, optimizers, batch))
        ref.append(phase_times_plain(plain, b))
    print(f"\n### phase breakdown: {name} / {system} (median ms of {len(ours)} actor updates)\n")
    print("| phase | hyperrl ms | plain torch ms | hyperrl - plain ms |")
    print("| --- | ---: | ---: | ---: |")
    total_o = total_r = 0.0
    for phase in PHASES:
        o = statistics.median(x[phase] for x in ours) * 1e3
        r = statistics.median(x[phase] for x in ref) * 1e3
        total_o, total_r = total_o + o, total_r + r
        print(f"| {phase} | {o:.3f} | {r:.3f} | {o - r:+.3f} |")
    print(f"| **sum** | {total_o:.3f} | {total_r:.3f} | {total_o - total_r:+.3f} |")

    from torch.profiler import ProfilerActivity, profile

    cycles = {"hyperrl": hyperrl_cycle(agent, optimizers, batch), "plain torch": plain_cycle(plain, b, 2)}
    for label, cycle in cycles.items():
        n = 0
        with profile(activities=[ProfilerActivity.CPU]) as prof:
            deadline = time.perf_counter() + max(1.0, 2 * args.seconds)
            while n < 1 or time.perf_counter() < deadline:
                cycle()
                n += 1
        print(f"\ntorch.profiler, {label}, {name} / {system}, {n} cycles, top 12 by self CPU time:")
        print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=12, max_name_column_width=40))


# ---------------------------------------------------------------------------- settings
def _verdict(cands: Sequence[Candidate]) -> str:
    """The fastest candidate by paired window ratios against the first, and its margin over the runner-up."""
    base = cands[0]
    scores = [1.0 if c is base else paired_ratio(c, base) for c in cands]
    best = cands[max(range(len(cands)), key=scores.__getitem__)]
    others = [c for c in cands if c is not best]
    ratios = [paired_ratio(best, c) for c in others]
    margin = min(ratios)
    if margin < 1.03:
        closest = others[ratios.index(margin)].label
        return f"no clear winner: {best.label} vs {closest} within {100 * (margin - 1):.1f}% (noise level)"
    return f"fastest: {best.label} (x{margin:.2f} over the next best)"


def report_group(title: str, cands: Sequence[Candidate], findings: list[str]) -> None:
    """Print a settings group and append its verdict to ``findings``."""
    print(f"\n{title}")
    base = cands[0]
    for c in cands:
        rel = f", x{paired_ratio(c, base):.2f} vs {base.label}" if c is not base else ""
        spread = f"[{min(c.rates):.3g}..{max(c.rates):.3g}]"
        print(f"  {c.label:32s} {c.median:10.3g} updates/s {spread}{rel}")
    verdict = _verdict(cands)
    print(f"  -> {verdict}")
    findings.append(f"{title}: {verdict}")


def settings(
    name: str,
    system: str,
    env: ParametricEnv,
    batch: TensorDictBase,
    args: argparse.Namespace,
    device: torch.device,
    findings: list[str],
) -> None:
    """Time ``deactivate_vmap``, bmm/einsum, Adam implementations (and ``torch.compile``) for agent ``name``."""
    hyper = AGENTS[name].arch == "hyper"
    where = f"{name} / {system}"

    def candidate(label: str, **extra: Any) -> Candidate:
        agent = new_agent(name, env, args, device, **extra)
        return Candidate(label, hyperrl_cycle(agent, agent.optimizers(), batch), int(agent.config.policy_delay))

    def vmap_group() -> list[Candidate]:
        return [
            candidate("deactivate_vmap=True", deactivate_vmap=True),
            candidate("deactivate_vmap=False", deactivate_vmap=False),
        ]

    def einsum_group(dv: bool) -> list[Candidate]:
        bmm = candidate(f"bmm (vmap off={dv})", deactivate_vmap=dv)
        ein = candidate(f"einsum (vmap off={dv})", deactivate_vmap=dv)
        ein.context = einsum_main_net
        return [bmm, ein]

    def adam_group() -> list[Candidate]:
        cands = []
        for label, kw in (
            ("Adam (default: for-loop on CPU)", {}),
            ("Adam(foreach=True)", {"foreach": True}),
            ("Adam(fused=True)", {"fused": True}),
        ):
            agent = new_agent(name, env, args, device)
            try:
                opts = adam_optimizers(agent, **kw)
            except (RuntimeError, ValueError) as err:  # fused may be unsupported on some devices
                print(f"  {label}: unavailable ({err})")
                continue
            cands.append(Candidate(label, hyperrl_cycle(agent, opts, batch), int(agent.config.policy_delay)))
        return cands

    def torchrl_path_group() -> list[Candidate]:
        reference = torchrl_path(new_agent(name, env, args, device))
        delay = int(reference.config.policy_delay)
        cycle = hyperrl_cycle(reference, reference.optimizers(), batch)
        return [
            candidate("project (bound networks, foreach target update)"),
            Candidate("TorchRL's TD3Loss methods + SoftUpdate", cycle, delay),
        ]

    # Factories, so that only one group's agents (hundreds of MB each at the paper's widths) live at a time.
    groups: list[tuple[str, Callable[[], list[Candidate]]]] = []
    if "vmap" in args.groups:
        groups.append((f"deactivate_vmap, {where}", vmap_group))
    if hyper and "einsum" in args.groups:
        for dv in (True, False) if args.einsum_both_vmap else (True,):
            groups.append((f"bmm vs einsum, deactivate_vmap={dv}, {where}", lambda dv=dv: einsum_group(dv)))
    if "adam" in args.groups:
        groups.append((f"Adam implementation, {where}", adam_group))
    if "torchrl_path" in args.groups:
        groups.append((f"TorchRL's own loss path, {where}", torchrl_path_group))
    if args.compile or "compile" in args.groups:
        groups.append(
            (f"torch.compile of the networks, {where}", lambda: compile_candidates(name, env, batch, args, device))
        )

    for title, make in groups:
        cands = make()
        if len(cands) < 2:
            print(f"\n{title}: skipped ({len(cands)} candidate)")
            continue
        warm_up(cands, args.warmup, device)
        time_interleaved(cands, args.seconds, args.repeats, device)
        report_group(title, cands, findings)
        del cands


def compile_candidates(
    name: str, env: ParametricEnv, batch: TensorDictBase, args: argparse.Namespace, device: torch.device
) -> list[Candidate]:
    """Eager vs ``nn.Module.compile()`` of the actor and critic modules (``deactivate_vmap=True``).

    The update itself (TensorDict plumbing, ``to_module`` parameter swaps, optimizer) stays eager; compiling
    the whole ``_update`` would break the graph at every TensorDict / ``to_module`` call.
    """
    eager = new_agent(name, env, args, device, deactivate_vmap=True)
    cands = [Candidate("eager", hyperrl_cycle(eager, eager.optimizers(), batch), int(eager.config.policy_delay))]
    agent = new_agent(name, env, args, device, deactivate_vmap=True)
    for module in (agent.actor.module, *(c.module for c in agent.critics)):
        module.compile()
    cycle = hyperrl_cycle(agent, agent.optimizers(), batch)
    start = time.perf_counter()
    try:
        cycle()
        cycle()
        sync(device)
    except Exception as err:  # noqa: BLE001 - report whatever the compiler raised
        print(f"  torch.compile failed after {time.perf_counter() - start:.1f} s: {type(err).__name__}: {err}"[:400])
        traceback.print_exc(limit=2)
        return cands
    print(f"\n  torch.compile: first two cycles (compilation) took {time.perf_counter() - start:.1f} s")
    cands.append(Candidate("torch.compile (modules)", cycle, int(agent.config.policy_delay)))
    return cands


# ---------------------------------------------------------------------------- precision
QUICK_EMBEDDING = [64, 64, 64]  # conf/protocol/quick.yaml


def bf16_instruction_sets() -> str:
    """The CPU's bfloat16 matrix instruction sets (``/proc/cpuinfo`` flags), or what the GPU is."""
    try:
        flags = set(Path("/proc/cpuinfo").read_text().split())
    except OSError:
        return "cpu flags n/a"
    found = sorted(f for f in flags if f.startswith("amx") or f in ("avx512_bf16", "avx512bf16"))
    return ", ".join(found) if found else "none (no amx_bf16, no avx512_bf16: bf16 matmuls are emulated)"


def matmul_rates(device: torch.device, n: int, seconds: float) -> dict[str, float]:
    """GFLOP/s of an ``n x n`` matmul: float32, bfloat16 tensors, and float32 under ``"medium"`` precision."""
    a, b = torch.randn(n, n, device=device), torch.randn(n, n, device=device)
    cases = {
        "fp32": (a, b, "fp32"),
        "bf16 tensors": (a.bfloat16(), b.bfloat16(), "fp32"),
        "fp32, matmul precision medium": (a, b, "bf16-matmul"),
    }
    rates = {}
    for label, (x, y, mode) in cases.items():
        with precision_scope(mode, device.type):
            x @ y
            sync(device)
            k, start = 0, time.perf_counter()
            while (elapsed := time.perf_counter() - start) < seconds or k == 0:
                x @ y
                sync(device)
                k += 1
        rates[label] = 2.0 * n**3 * k / elapsed / 1e9
    return rates


def precision_candidates(
    name: str, env: ParametricEnv, batch: TensorDictBase, args: argparse.Namespace, device: torch.device
) -> list[Candidate]:
    """One candidate per precision: a fresh agent built in it, its updates inside :func:`precision_scope`."""
    cands = []
    for precision in PRECISIONS:
        agent = new_agent(name, env, args, device, precision=precision)
        cands.append(
            Candidate(
                precision,
                hyperrl_cycle(agent, agent.optimizers(), batch),
                int(agent.config.policy_delay),
                context=lambda p=precision: precision_scope(p, device.type),
            )
        )
    return cands


def profile_precisions(cands: Sequence[Candidate], title: str, device: torch.device) -> None:
    """``--precision --profile``: one cycle of each precision under ``torch.profiler``, top operators by self time."""
    from torch.profiler import ProfilerActivity, profile

    activities = [ProfilerActivity.CPU] + ([ProfilerActivity.CUDA] if device.type == "cuda" else [])
    for c in cands:
        with c.context(), profile(activities=activities, record_shapes=True) as prof:
            c.cycle()
            sync(device)
        print(f"\ntorch.profiler, {title}, {c.label}, one cycle, top 8 by self CPU time (input dtypes in the shapes):")
        table = prof.key_averages(group_by_input_shape=True).table(
            sort_by="self_cpu_time_total", row_limit=8, max_name_column_width=28, max_shapes_column_width=60
        )
        print(table)


def precision_comparison(
    args: argparse.Namespace, envs: dict[str, ParametricEnv], batches: dict[str, TensorDictBase], device: torch.device
) -> int:
    """``--precision``: updates/s of each precision, alternating windows; prints ``bf16_speedup_hyperl``."""
    print(f"\nbf16 instruction sets: {bf16_instruction_sets()}")
    for label, rate in matmul_rates(device, 2048, seconds=1.0).items():
        print(f"  2048 x 2048 matmul, {label}: {rate:.1f} GFLOP/s")
    # --quick (gpu_check.sh --tiny): the quick widths only, a smoke test of the comparison.
    widths = {"quick": QUICK_EMBEDDING} if args.quick else {"paper": list(PAPER_EMBEDDING), "quick": QUICK_EMBEDDING}
    rows, speedups = [], []
    for s in args.systems:
        for a in [a for a in args.agents if a in (RATIO_AGENT, "td3")]:
            for width, embedding in widths.items() if AGENTS[a].arch == "hyper" else [("default", None)]:
                run_args = argparse.Namespace(**{**vars(args), "embedding": embedding or args.embedding})
                cands = precision_candidates(a, envs[s], batches[s], run_args, device)
                warm_up(cands, args.warmup, device)
                time_interleaved(cands, args.seconds, args.repeats, device)
                fp32 = cands[0]
                ratios = {c.label: paired_ratio(c, fp32) for c in cands[1:]}
                rows.append((a, s, width, cands, ratios))
                print(
                    f"  {a:8s} {s:5s} {width:7s} "
                    + "  ".join(f"{c.label} {c.median:.3g}/s" for c in cands)
                    + "  "
                    + "  ".join(f"{k}/fp32 {v:.2f}" for k, v in ratios.items())
                    + f"  ({_load()})",
                    flush=True,
                )
                if a == RATIO_AGENT and width == "paper":
                    speedups.append(max(ratios.values()))
                if args.profile and a == RATIO_AGENT:
                    profile_precisions(cands, f"{a} / {s} / {width} widths", device)
    print("\n## updates per second by precision (median of alternating windows; ratios: median of paired windows)\n")
    ratio_columns = " | ".join(f"{p}/fp32" for p in PRECISIONS[1:])
    print("| agent | system | widths | " + " | ".join(PRECISIONS) + " | " + ratio_columns + " |")
    print("| --- | --- | --- |" + " ---: |" * (2 * len(PRECISIONS) - 1))
    for a, s, width, cands, ratios in rows:
        print(
            f"| {a} | {s} | {width} | "
            + " | ".join(f"{c.median:.3g}" for c in cands)
            + " | "
            + " | ".join(f"{r:.2f}" for r in ratios.values())
            + " |"
        )
    if speedups:
        print(f"\nbf16_speedup_hyperl: {min(speedups):.2f}")
    else:
        print(f"\nbf16_speedup_hyperl: n/a (it is measured on {RATIO_AGENT} at the paper's widths, without --quick)")
    return 0


# ---------------------------------------------------------------------------- main
def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--device", default="auto", help="auto (cuda if available), cpu or cuda[:i]")
    td3_agents = [name for name, cfg in AGENTS.items() if cfg.algorithm == "td3"]  # plain_td3.py is TD3 only
    parser.add_argument("--agents", nargs="+", choices=td3_agents, default=td3_agents)
    parser.add_argument("--systems", nargs="+", choices=SYSTEMS, default=list(SYSTEMS))
    parser.add_argument(
        "--embedding",
        type=int,
        nargs="+",
        default=None,
        help=f"hypernetwork stage widths (default: the paper's {' '.join(map(str, PAPER_EMBEDDING))})",
    )
    parser.add_argument("--seconds", type=float, default=None, help="seconds per timing window (default 1, quick 0.3)")
    parser.add_argument("--repeats", type=int, default=None, help="windows per implementation (default 5, quick 3)")
    parser.add_argument("--warmup", type=int, default=2, help="untimed cycles per candidate")
    parser.add_argument("--threads", type=int, default=None, help="torch.set_num_threads (default: torch's)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--quick", action="store_true", help="embedding 64 64 64 (unless given), short windows")
    parser.add_argument("--check", action="store_true", help="only run the equivalence check")
    parser.add_argument("--no-check", action="store_true", help="skip the equivalence check")
    parser.add_argument("--check-rtol", type=float, default=1e-4)
    parser.add_argument("--no-settings", action="store_true", help="skip the vmap / einsum / Adam comparisons")
    parser.add_argument(
        "--settings-systems",
        nargs="+",
        choices=SYSTEMS,
        default=["ks"],
        help="systems for the settings comparisons (default: ks)",
    )
    parser.add_argument(
        "--groups",
        nargs="+",
        choices=SETTING_GROUPS,
        default=[g for g in SETTING_GROUPS if g != "compile"],
        help="settings comparisons to run (compile only with --compile or when named here)",
    )
    parser.add_argument("--einsum-both-vmap", action="store_true", help="bmm vs einsum also with deactivate_vmap=False")
    parser.add_argument("--compile", action="store_true", help="also time torch.compile of the networks")
    parser.add_argument("--profile", action="store_true", help="phase breakdown + torch.profiler for hyperl, td3")
    parser.add_argument(
        "--adam",
        choices=list(ADAM),
        default="fused",
        help="Adam implementation for BOTH implementations in the main table (default: fused, as agent.optimizers())",
    )
    parser.add_argument(
        "--malloc-tune",
        action="store_true",
        help="mallopt: keep freed large blocks (glibc) instead of mmap/munmap per temporary",
    )
    parser.add_argument("--peak-sizes", type=int, nargs="+", default=[1024, 2048])
    parser.add_argument(
        "--precision", action="store_true", help="time each precision (fp32, bf16, bf16-matmul) instead of plain torch"
    )
    args = parser.parse_args(argv)
    if args.embedding is None:
        args.embedding = [64, 64, 64] if args.quick else list(PAPER_EMBEDDING)
    if args.seconds is None:
        args.seconds = 0.3 if args.quick else 1.0
    if args.repeats is None:
        args.repeats = 3 if args.quick else 5
    return args


def _load() -> str:
    try:
        return "load average " + " ".join(f"{x:.2f}" for x in os.getloadavg())
    except OSError:
        return "load average n/a"


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    malloc = tune_malloc() if args.malloc_tune else "glibc malloc defaults"
    torch.set_flush_denormal(True)
    if args.threads is not None:
        torch.set_num_threads(args.threads)
    device = resolve(args.device)
    name = torch.cuda.get_device_name(device) if device.type == "cuda" else platform.processor() or "cpu"
    print(f"device: {device} ({name}); torch {torch.__version__}, python {platform.python_version()}")
    print(f"torch threads: {torch.get_num_threads()}, cpu cores: {os.cpu_count()}, {_load()}")
    print(
        f"hyperl embedding: {' '.join(map(str, args.embedding))}, batch {BATCH}, policy delay 2; "
        f"windows: {args.repeats} x {args.seconds:g} s per implementation, alternating"
    )
    print(f"Adam: {args.adam} (both implementations); {malloc}")
    load = os.getloadavg()[0] if hasattr(os, "getloadavg") else 0.0
    if device.type == "cpu" and torch.get_num_threads() > 1 and load > 0.5:
        print(
            f"WARNING: load average {load:.1f} with {torch.get_num_threads()} torch threads on {os.cpu_count()} "
            "cores: when other processes compete for the cores, every multithreaded op waits for a descheduled "
            "worker and small-op throughput collapses (10-30x seen here); --threads 1 gives stable numbers on a "
            "shared machine"
        )
    wall = time.perf_counter()

    envs = {s: make_env(s, 1, device, args.seed) for s in args.systems}
    batches = {s: replay_batch(s, device, args.seed) for s in args.systems}
    for s in args.systems:
        print(f"  {s}: (obs, params, action) = {env_dims(envs[s])}")

    # ---- equivalence
    failures = 0
    if not args.no_check:
        # The startup check is about the update machinery, not the widths: it runs at a small embedding
        # unless --check asks for the check alone (then at --embedding).
        check_args = args if args.check else argparse.Namespace(**{**vars(args), "embedding": CHECK_EMBEDDING})
        print(
            "\nequivalence check (policy_noise=0, same weights and batch; losses before and after 2 cycles; "
            f"embedding {' '.join(map(str, check_args.embedding))}):"
        )
        for s in args.systems:
            for a in args.agents:
                ok, msg = check_equivalence(a, s, envs[s], batches[s], check_args, device)
                failures += not ok
                print(f"  {'OK  ' if ok else 'FAIL'} {a:12s} {s:5s} {msg}", flush=True)
        print(f"check: {'passed' if not failures else f'FAILED ({failures})'} [{time.perf_counter() - wall:.0f} s]")
        if args.check:
            return int(failures > 0)
    if args.precision:
        return precision_comparison(args, envs, batches, device) or int(failures > 0)

    # ---- matmul peak
    peaks = matmul_peak(device, args.peak_sizes, seconds=1.0)
    peak = max(peaks.values())
    print("\ndense float32 matmul peak: " + ", ".join(f"n={n}: {g:.1f} GFLOP/s" for n, g in peaks.items()))
    print(f"[{time.perf_counter() - wall:.0f} s]")

    # ---- hyperrl vs plain torch
    results: dict[tuple[str, str], tuple[Candidate, Candidate, float, float]] = {}
    print()
    for s in args.systems:
        for a in args.agents:
            agent = new_agent(a, envs[s], args, device)
            plain = PlainTD3.from_agent(agent, env_dims(envs[s]), adam_kwargs=ADAM[args.adam])
            delay = int(agent.config.policy_delay)
            # The same Adam on both sides (agent.optimizers() ships the fused one), so the ratio is TorchRL's cost.
            optimizers = adam_optimizers(agent, **ADAM[args.adam])
            ours = Candidate("hyperrl", hyperrl_cycle(agent, optimizers, batches[s]), delay)
            ref = Candidate("plain torch", plain_cycle(plain, batch_tensors(batches[s]), delay), delay)
            warm_up([ours, ref], args.warmup, device)
            flops = (flops_per_update(ours), flops_per_update(ref))
            time_interleaved([ours, ref], args.seconds, args.repeats, device)
            results[a, s] = (ours, ref, *flops)
            print(
                f"  {a:12s} {s:5s} hyperrl {ours.median:9.3g}/s  plain {ref.median:9.3g}/s  "
                f"ratio {paired_ratio(ours, ref):.3f}  ({_load()}) [{time.perf_counter() - wall:.0f} s]",
                flush=True,
            )

    # ---- settings
    findings: list[str] = []
    if not args.no_settings:
        print("\n## settings (hyperrl update step; alternating windows; median updates/s [min..max])")
        for s in args.settings_systems:
            if s not in envs:
                continue
            for a in (RATIO_AGENT, "td3"):
                if a in args.agents:
                    settings(a, s, envs[s], batches[s], args, device, findings)
        print(f"[{time.perf_counter() - wall:.0f} s]")

    # ---- profile
    low = [
        s
        for s in args.systems
        if (RATIO_AGENT, s) in results and paired_ratio(*results[RATIO_AGENT, s][:2]) < TARGET_RATIO
    ]
    if low and args.quick and not args.profile:
        print(f"\n{RATIO_AGENT} ratio below {TARGET_RATIO} on {low} (quick run; --profile for the breakdown)")
    elif args.profile or low:
        if low:
            print(f"\n{RATIO_AGENT} ratio below {TARGET_RATIO} on {low}: profiling")
        for s in low or args.systems[-1:]:
            for a in (RATIO_AGENT, "td3"):
                if a in args.agents:
                    breakdown(a, s, envs[s], batches[s], args, device)

    # ---- tables
    print("\n## updates per second (median of alternating windows; ratio = median of paired window ratios)\n")
    print("| agent | system | hyperrl updates/s | plain torch updates/s | ratio |")
    print("| --- | --- | ---: | ---: | ---: |")
    for (a, s), (ours, ref, _, _) in results.items():
        print(f"| {a} | {s} | {ours.median:.3g} | {ref.median:.3g} | {paired_ratio(ours, ref):.3f} |")
    print(f"\n## FLOPs and throughput (FlopCounterMode, matmul-like ops; peak {peak:.1f} GFLOP/s)\n")
    print(
        "| agent | system | MFLOP/update hyperrl | MFLOP/update plain | hyperrl GFLOP/s | plain GFLOP/s "
        "| hyperrl % of peak |"
    )
    print("| --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for (a, s), (ours, ref, f_ours, f_ref) in results.items():
        g_ours, g_ref = f_ours * ours.median / 1e9, f_ref * ref.median / 1e9
        print(
            f"| {a} | {s} | {f_ours / 1e6:,.1f} | {f_ref / 1e6:,.1f} | {g_ours:.2f} | {g_ref:.2f} "
            f"| {100 * g_ours / peak:.1f}% |"
        )
    for (a, s), (ours, _, f_ours, _) in results.items():
        if a == RATIO_AGENT:
            print(
                f"{a} {s}: {f_ours:.4g} FLOP per update, {f_ours * ours.median / 1e9:.2f} GFLOP/s, "
                f"{100 * f_ours * ours.median / 1e9 / peak:.1f}% of the {peak:.1f} GFLOP/s matmul peak"
            )
    if findings:
        print("\n## settings verdicts\n")
        for f in findings:
            print(f"- {f}")
    print(f"\nwall time {time.perf_counter() - wall:.0f} s; {_load()}")
    if failures:
        print(f"WARNING: equivalence check failed for {failures} agent/system pairs")
    ratios = {s: paired_ratio(*results[RATIO_AGENT, s][:2]) for s in args.systems if (RATIO_AGENT, s) in results}
    if ratios:
        per = ", ".join(f"{s} {r:.3f}" for s, r in ratios.items())
        print(
            f"ratio_vs_plain_torch is {RATIO_AGENT}'s hyperrl/plain updates/s, the minimum over systems ({per}); "
            f"embedding {' '.join(map(str, args.embedding))}, {torch.get_num_threads()} threads, Adam {args.adam}, "
            f"{'tuned' if args.malloc_tune else 'default'} malloc"
        )
        print(f"ratio_vs_plain_torch: {min(ratios.values()):.3f}")
    else:
        print(f"ratio_vs_plain_torch: n/a (needs --agents {RATIO_AGENT})")
    td3_ratios = {s: paired_ratio(*results["td3", s][:2]) for s in args.systems if ("td3", s) in results}
    if td3_ratios:
        per = ", ".join(f"{s} {r:.3f}" for s, r in td3_ratios.items())
        print(f"td3_ratio_vs_plain_torch is td3's hyperrl/plain updates/s, the minimum over systems ({per})")
        print(f"td3_ratio_vs_plain_torch: {min(td3_ratios.values()):.3f}")
    else:
        print("td3_ratio_vs_plain_torch: n/a (needs --agents td3)")
    return int(failures > 0)


if __name__ == "__main__":
    sys.exit(main())

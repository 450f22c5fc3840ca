"""The optimality gap: every trained policy against MPC, open loop, zero and random control, same instances.

:func:`compare` rolls every controller out on the same instances and gives one :class:`MethodResult` each;
:mod:`hyperrl.control.tables` turns them into ``python -m hyperrl.control``'s tables and figure.
"""

from __future__ import annotations

import logging
import time
from collections import defaultdict
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase

from hyperrl.agents.policy import load_policy, read_policy_record
from hyperrl.common.errors import ConfigError
from hyperrl.common.run_folder import POLICY_FILE, find_runs
from hyperrl.control.core import mpc, open_loop, policy_rollout, replay, start_state
from hyperrl.control.planners import PlannerSettings
from hyperrl.envs import ParametricEnv, make_env, resolve_system
from hyperrl.envs.factory import env_keywords
from hyperrl.envs.rollouts import rollout_returns

__all__ = ["PolicyRun", "MethodResult", "REFERENCES", "find_policy_runs", "compare"]

logger = logging.getLogger(__name__)

AGENT_ORDER = ["hyperl", "td3_huber", "td3", "td3_2layers", "td3_nomu"]

REFERENCES = ("mpc", "open_loop", "zero", "random")


@dataclass(frozen=True)
class PolicyRun:
    """A trained policy file and what its record says about it."""

    path: Path
    agent: str
    seed: int | None
    env_cfg: dict[str, Any]

    @property
    def env_name(self) -> str:
        return str(self.env_cfg.get("name", self.env_cfg.get("system")))


@dataclass
class MethodResult:
    """One controller's episodes on the shared instances."""

    agent: str
    seed: int | None
    returns: torch.Tensor
    lengths: torch.Tensor
    terminated: torch.Tensor  # (episodes,) bool: the episode ended by the system's termination (reached its goal)
    seconds_per_step: float
    wall_seconds: float
    first_params: torch.Tensor = field(repr=False)
    first_observation: torch.Tensor = field(repr=False)


def find_policy_runs(paths: Sequence[str | Path], *, include_unfinished: bool = False) -> list[PolicyRun]:
    """The policies of the run folders under ``paths`` (:func:`~hyperrl.common.run_folder.find_runs`), one env's.

    Unfinished runs (their ``actor.pt`` is rewritten at every checkpoint) are skipped unless
    ``include_unfinished``. Raises :class:`~hyperrl.common.errors.ConfigError` when a path does not exist,
    nothing is found, or the runs belong to different envs.
    """
    runs = []
    for folder in find_runs(paths, finished_only=not include_unfinished):
        try:
            record = read_policy_record(folder)
        except (ValueError, FileNotFoundError) as err:
            raise ConfigError(str(err)) from None
        runs.append(PolicyRun(folder / POLICY_FILE, str(record["agent"]), record.get("seed"), dict(record["env"])))
    by_env: dict[str, int] = defaultdict(int)
    for run in runs:
        by_env[run.env_name] += 1
    if len(by_env) > 1:
        listing = ", ".join(f"{name} ({count} runs)" for name, count in sorted(by_env.items()))
        raise ConfigError(f"the runs belong to different envs: {listing}; compare one env at a time")
    reference = _effective_env_config(runs[0].env_cfg)
    for run in runs[1:]:
        if _effective_env_config(run.env_cfg) != reference:
            raise ConfigError(f"{run.path} was trained on a different {run.env_name} configuration than {runs[0].path}")
    return sorted(runs, key=_run_order)


def _plain(value: Any) -> Any:
    if isinstance(value, list | tuple):
        return [_plain(v) for v in value]
    return float(value) if isinstance(value, int | float) and not isinstance(value, bool) else value


def _effective_env_config(env_cfg: Mapping[str, Any]) -> dict[str, Any]:
    """``env_cfg`` with the env constructor's defaults filled in, so that an older record that left a key to
    its default and a newer one that spells it out compare equal when they describe the same env."""
    try:
        keywords = env_keywords(resolve_system(env_cfg.get("system")))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    full: dict[str, Any] = {
        name: parameter.default for name, parameter in keywords.items() if parameter.default is not parameter.empty
    }
    full.update(env_cfg)
    return {k: _plain(v) for k, v in full.items()}


def _run_order(run: PolicyRun) -> tuple:
    rank = AGENT_ORDER.index(run.agent) if run.agent in AGENT_ORDER else len(AGENT_ORDER)
    return (rank, run.agent, -1 if run.seed is None else run.seed, str(run.path))


def _result(
    name: str, seed: int | None, rollout: TensorDictBase, controller_seconds: float, wall: float
) -> MethodResult:
    stats = rollout_returns(rollout)
    lengths = stats["length"]
    active_steps = max(int(lengths.max()), 1)
    return MethodResult(
        agent=name,
        seed=seed,
        returns=stats["return"].detach().cpu().double(),
        lengths=lengths.cpu(),
        terminated=stats["terminated"].cpu(),
        seconds_per_step=controller_seconds / active_steps,
        wall_seconds=wall,
        first_params=rollout["params"][..., 0, :].detach().cpu().double(),
        first_observation=rollout["observation"][..., 0, :].detach().cpu().double(),
    )


def compare(
    runs: Sequence[PolicyRun],
    *,
    episodes: int,
    seed: int,
    mpc_settings: PlannerSettings,
    open_loop_iterations: int | None,
    max_steps: int | None = None,
    device: str = "cpu",
) -> tuple[list[MethodResult], ParametricEnv]:
    """Evaluate every run and the reference controllers on the same ``episodes`` instances.

    The instances (mu and the full initial state, after the KS burn-in) come from one reset of
    ``make_env(env_cfg, batch_size=episodes, seed=seed)``; every controller starts from
    ``env.reset`` of exactly those. ``open_loop_iterations=None`` leaves the open loop out.
    """
    env_cfg = runs[0].env_cfg
    env = make_env(env_cfg, batch_size=episodes, seed=seed, device=device, max_steps=max_steps)
    instances = start_state(env, env.reset())
    results: list[MethodResult] = []

    def fresh() -> TensorDictBase:
        return env.reset(instances.clone())

    for run in runs:
        start = time.perf_counter()
        policy = load_policy(run.path, device=device)
        rollout, seconds = policy_rollout(env, fresh(), policy)
        results.append(_result(run.agent, run.seed, rollout, seconds, time.perf_counter() - start))
        logger.info("%s seed %s: %.2f", run.agent, run.seed, float(results[-1].returns.mean()))

    start = time.perf_counter()
    rollout, seconds = mpc(env, fresh(), settings=mpc_settings, seed=seed, progress=True, return_seconds=True)
    results.append(_result("mpc", None, rollout, seconds, time.perf_counter() - start))
    logger.info("mpc: %.2f in %.0f s", float(results[-1].returns.mean()), results[-1].wall_seconds)

    if open_loop_iterations is not None:
        start = time.perf_counter()
        rollout, seconds = open_loop(env, fresh(), iterations=open_loop_iterations, return_seconds=True, progress=True)
        # An open loop plans once, before the episode: its compute is spread over the episode's steps.
        results.append(_result("open_loop", None, rollout, seconds, time.perf_counter() - start))

    shape = (episodes, env.max_steps, env.action_dim)
    start = time.perf_counter()
    results.append(_result("zero", None, replay(env, fresh(), torch.zeros(shape)), 0.0, time.perf_counter() - start))
    generator = torch.Generator().manual_seed(seed)
    random_actions = 2 * torch.rand(shape, generator=generator) - 1
    start = time.perf_counter()
    results.append(_result("random", None, replay(env, fresh(), random_actions), 0.0, time.perf_counter() - start))
    return results, env

"""Evaluating policies: the training-time evaluation, the random-action reference, and re-evaluation of a finished run.

With :mod:`hyperrl.evaluation.maps` (grids over mu), the one place where policies are evaluated; training,
``python -m hyperrl.evaluate`` and ``hyperrl.control`` import from here.
"""

from __future__ import annotations

from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf
from torchrl.envs import EnvBase, ExplorationType, set_exploration_type

from hyperrl.agents.policy import load_policy
from hyperrl.common.run_folder import CONFIG_FILE
from hyperrl.envs import make_env
from hyperrl.envs.rollouts import rollout_returns

# The random reference's own stream is its seed + this (the trainer's: the run's seed), apart from eval_seed's.
RANDOM_ACTIONS_OFFSET = 20_000

__all__ = [
    "RANDOM_ACTIONS_OFFSET",
    "episode_sums",
    "eval_seed",
    "evaluate",
    "evaluate_run",
    "random_policy_return",
    "seeded_random_actions",
]


def episode_sums(values: torch.Tensor, done: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Per-episode sums of ``values`` ``(n_envs, T, k)`` for episodes that end in this batch.

    Every row starts a fresh episode at ``t = 0`` (the collector resets at each iteration). Returns
    ``(sums (n_episodes, k), lengths (n_episodes,), end_time (n_episodes,))``, ordered by when the
    episodes end (then by env index); an unfinished tail at the end of a row is left out.
    """
    n_envs, horizon = done.shape
    running = torch.cumsum(values, dim=1)  # (n, T, k)
    done_t, done_env = torch.nonzero(done.T, as_tuple=True)  # time-major order
    order = torch.argsort(done_env * horizon + done_t, stable=True)  # group by env to find predecessors
    env_sorted, t_sorted = done_env[order], done_t[order]
    first = torch.ones_like(env_sorted, dtype=torch.bool)
    first[1:] = env_sorted[1:] != env_sorted[:-1]
    prev_t = torch.where(first, torch.full_like(t_sorted, -1), torch.roll(t_sorted, 1))
    end_value = running[env_sorted, t_sorted]
    start_value = torch.where(first[:, None], torch.zeros_like(end_value), running[env_sorted, prev_t.clamp(min=0)])
    sums, lengths = end_value - start_value, t_sorted - prev_t
    back = torch.argsort(order)  # undo the env grouping: back to time-major order
    return sums[back], lengths[back], t_sorted[back]


@torch.no_grad()
def evaluate(env: EnvBase, policy, seed: int) -> dict[str, torch.Tensor]:
    """One deterministic episode in each of the ``env.batch_size`` envs, the same episodes at every call.

    ``policy=None`` takes uniform random actions (the reference a learning curve must beat).
    """
    env.set_seed(seed)
    with set_exploration_type(ExplorationType.DETERMINISTIC):
        rollout = env.rollout(env.max_steps, policy, break_when_any_done=False)
    return rollout_returns(rollout)


# ---------------------------------------------------------------------------- a finished run
@contextmanager
def seeded_random_actions(seed: int, device: torch.device | str = "cpu") -> Iterator[None]:
    """Uniform random actions (``policy=None``) drawn from torch's global generator seeded from ``seed``.

    A fresh process seeds that generator at random (torch 2.13), so an unseeded random reference would differ
    from one process to the next. Its own stream: the caller's generator state is put back afterwards.
    """
    with torch.random.fork_rng(devices=[device] if torch.device(device).type == "cuda" else []):
        torch.manual_seed(int(seed) + RANDOM_ACTIONS_OFFSET)
        yield


def random_policy_return(eval_env: EnvBase, seed: int, device: torch.device | str = "cpu") -> float:
    """The mean evaluation return of uniform random actions: the reference every agent of the env is compared to.

    Its own RNG stream (:func:`seeded_random_actions`): the same reference for every agent of a training seed,
    and no effect on training.
    """
    with seeded_random_actions(seed, device):
        return float(evaluate(eval_env, None, eval_seed(seed))["return"].mean())


def eval_seed(seed: int) -> int:
    """The evaluation env's own seed stream for training seed ``seed`` (re-seeded before every evaluation)."""
    return int(seed) + 10_000


def evaluate_run(run_dir: str | Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Re-evaluate the final actor of ``run_dir`` on the run's own evaluation episodes.

    Its ``return_mean`` is the run's last ``eval_return_mean`` (``metrics.csv``): the test that the policy
    file holds the policy that was trained.
    """
    run_dir = Path(run_dir)
    config_path = run_dir / CONFIG_FILE
    if not config_path.exists():
        raise FileNotFoundError(f"{run_dir} holds no config.yaml")
    config = OmegaConf.to_container(OmegaConf.load(config_path), resolve=True)
    policy = load_policy(run_dir, device=device)
    protocol = config["protocol"]
    seed = eval_seed(config["seed"])
    env = make_env(
        config["env"],
        batch_size=int(protocol["eval_episodes"]),
        seed=seed,
        device=device,
        max_steps=protocol.get("max_steps"),
    )
    result = evaluate(env, policy, seed)
    returns = result["return"].double()
    return {
        "env": config["env"]["name"],
        "agent": config["agent"]["name"],
        "seed": int(config["seed"]),
        "episodes": returns.numel(),
        "return_mean": float(returns.mean()),
        "return_std": float(returns.std(unbiased=False)),
        "returns": returns.tolist(),
        "state_cost_mean": float(result["state_cost"].double().mean()),
    }

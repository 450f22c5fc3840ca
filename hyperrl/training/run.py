"""A checked training run and what both training loops share: the run folder's files, loggers and checkpoint.

:func:`hyperrl.training.train.prepare_run` makes a :class:`TrainingRun` after every check; the replay-buffer loop
(:mod:`~hyperrl.training.replay_loop`) and the loop through the physics (:mod:`~hyperrl.training.physics_loop`)
both take it. Each
loop's pieces extend :class:`RunPieces`, and both write through the same steps:

- :func:`open_run_folder` and :func:`open_logs` to start;
- :func:`evaluate_when_due`, :func:`log_rows` and :func:`show_progress` at each iteration;
- :func:`save_run_state` for ``actor.pt`` and ``checkpoint.pt``;
- :func:`restore_training_state` and :func:`restore_torch_rng` on resume;
- :func:`close_logs` at the end.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from torchrl.envs import EnvBase

from hyperrl.agents.base import env_dims
from hyperrl.agents.policy import policy_record, save_policy
from hyperrl.common.run_folder import CHECKPOINT_FILE, METRICS_FILE, POLICY_FILE
from hyperrl.envs import ParametricEnv
from hyperrl.evaluation.rollouts import eval_seed, evaluate, random_policy_return
from hyperrl.training.loggers import ProgressBar, WandbRun
from hyperrl.training.persistence import MetricsCSV, NewEpisodes, Progress, write_checkpoint, write_config
from hyperrl.training.protocol import Protocol

__all__ = [
    "TrainingRun",
    "RunPieces",
    "open_run_folder",
    "open_logs",
    "log_rows",
    "show_progress",
    "save_run_state",
    "restore_training_state",
    "restore_torch_rng",
    "close_logs",
    "evaluate_when_due",
]


@dataclass
class TrainingRun:
    """A checked run: its resolved config (what ``config.yaml`` and the checkpoint record) and what it implies."""

    config: dict[str, Any]
    run_dir: Path
    device: torch.device
    agent_name: str
    agent_cfg: dict[str, Any]
    protocol: Protocol
    precision: str
    seed: int
    resume: bool
    finished: dict[str, Any] | None = None  # resume=auto on a finished run: its summary, and nothing to do
    overwrite: bool = False  # overwrite=true: the folder's old run is removed before this one starts

    @property
    def eval_seed(self) -> int:
        return eval_seed(self.seed)

    @property
    def checkpoint_path(self) -> Path:
        return self.run_dir / CHECKPOINT_FILE

    @property
    def reset_at_each_iter(self) -> bool:
        return self.config["collector"]["reset_at_each_iter"]

    @property
    def two_stage(self) -> bool:
        """Whether the policy learns from what it would see in deployment (noisy or estimated mu), not the truth."""
        return str(self.config.get("params_source", "true")) != "true"


@dataclass
class RunPieces:
    """What every training loop works with: envs, agent, optimisers, and the run's counters, files and loggers."""

    env: ParametricEnv
    eval_env: ParametricEnv
    agent: Any  # an Agent or a ShacAgent: both have .config, .actor, .loss
    optimizers: Sequence[torch.optim.Optimizer]
    progress: Progress
    metrics: MetricsCSV
    wandb: WandbRun
    bar: ProgressBar


def open_run_folder(run: TrainingRun, checkpoint: dict[str, Any] | None) -> WandbRun:
    """Create the folder, write ``config.yaml`` and open the W&B run (the checkpoint's, on resume)."""
    config = run.config
    run.run_dir.mkdir(parents=True, exist_ok=True)
    wandb = WandbRun(
        config.get("logger", {}).get("wandb", {}), run.run_dir, config,
        checkpoint["progress"]["wandb_id"] if checkpoint else None,
    )  # fmt: skip
    write_config(run.run_dir, config)
    return wandb


def open_logs(
    run: TrainingRun, eval_env: ParametricEnv, progress: Progress, wandb: WandbRun, resumed: bool
) -> tuple[MetricsCSV, ProgressBar]:
    """``metrics.csv`` (cut back to the checkpoint's rows on resume), the random-policy reference and the bar."""
    progress.wandb_id = wandb.id
    metrics = MetricsCSV(run.run_dir / METRICS_FILE, keep_rows=progress.rows if resumed else None)
    if progress.random_return is None:
        progress.random_return = random_policy_return(eval_env, run.seed, run.device)
    bar = ProgressBar(
        total=run.protocol.total_episodes,
        initial=run.protocol.spent(progress.episodes, progress.frames, eval_env.max_steps),
        desc=f"{run.config['env'].get('name', '')}/{run.agent_name}",
        enabled=run.config.get("logger", {}).get("progress", True),
    )
    return metrics, bar


def log_rows(pieces: RunPieces, rows: list[dict[str, Any]]) -> None:
    """Append the rows to ``metrics.csv`` (fsynced) and W&B, and count them for the checkpoint."""
    pieces.metrics.append(rows)
    pieces.wandb.log(rows)
    pieces.progress.rows += len(rows)


def show_progress(pieces: RunPieces, new_episodes: int, frames: int, seconds: float) -> None:
    """Advance the bar by the new episodes, with the last evaluation, this iteration's frames/s and the updates."""
    evaluations = pieces.progress.evaluations
    pieces.bar.advance(
        new_episodes,
        last_eval=evaluations[-1]["eval_return_mean"] if evaluations else float("nan"),
        frames=frames,
        seconds=seconds,
        updates=pieces.progress.updates,
    )


def save_run_state(
    run: TrainingRun, pieces: RunPieces, buffer: dict[str, Any], rng: dict[str, Any], **policy_extra: Any
) -> None:
    """Write ``actor.pt``, then ``checkpoint.pt``: everything to continue exactly from the next iteration.

    ``buffer`` is what stands in for the loop's data (the replay buffer, or SHAC's episodes in flight); ``rng``
    adds the env's RNG states to the torch (and CUDA) ones. The policy file first: a kill between the two writes
    repeats this iteration on resume, which rewrites it identically, so ``actor.pt`` is never older than the
    checkpoint.
    """
    agent, device = pieces.agent, run.device
    record = policy_record(
        run.agent_name, agent.config, agent.actor, env_dims(pieces.env), run.config["env"],
        seed=run.seed, episodes=pieces.progress.episodes, precision=run.precision, **policy_extra,
    )  # fmt: skip
    save_policy(record, run.run_dir / POLICY_FILE)
    write_checkpoint(
        run.checkpoint_path,
        config=run.config,
        loss=agent.loss.state_dict(),
        optimizers=[opt.state_dict() for opt in pieces.optimizers],
        buffer=buffer,
        rng={
            "torch": torch.get_rng_state(),
            **rng,
            "cuda": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
        },
        progress=pieces.progress,
    )


def restore_training_state(
    checkpoint: dict[str, Any], agent: Any, optimizers: Sequence[torch.optim.Optimizer]
) -> Progress:
    """Load the checkpoint's networks (the loss module's state) and optimiser states; return its counters."""
    agent.loss.load_state_dict(checkpoint["loss"])
    for optimizer, state in zip(optimizers, checkpoint["optimizers"], strict=True):
        optimizer.load_state_dict(state)
    return Progress(**checkpoint["progress"])


def restore_torch_rng(rng: dict[str, Any], device: torch.device) -> None:
    """Put back the checkpoint's torch RNG state, and the CUDA one on a GPU run."""
    torch.set_rng_state(rng["torch"])
    if device.type == "cuda" and rng.get("cuda") is not None:
        torch.cuda.set_rng_state(rng["cuda"], device)


def close_logs(pieces: RunPieces) -> None:
    """Close the bar and the W&B run."""
    pieces.bar.close()
    pieces.wandb.close()


def evaluate_when_due(
    eval_env: EnvBase, actor: Any, seed: int, progress: Progress, protocol: Protocol, episodes: NewEpisodes
) -> dict[str, float]:
    """Evaluate ``actor`` when the new ``episodes`` cross a multiple of ``eval_every``, and after the last one.

    Returns the evaluation's ``metrics.csv`` columns (empty when none was due) and records it in ``progress``.
    Both training loops evaluate by this rule, on the evaluation env of seed :func:`eval_seed`.
    """
    every, (before, after) = protocol.eval_every, episodes.spent
    crossed = before // every < after // every
    final = after >= protocol.total_episodes
    if not episodes.count or not (crossed or final):
        return {}
    returns = evaluate(eval_env, actor, seed)
    columns = {
        "eval_return_mean": float(returns["return"].mean()),
        "eval_return_std": float(returns["return"].std(unbiased=False)),
    }
    progress.evaluations.append(
        {"episode": progress.episodes, **columns, "eval_state_cost": float(returns["state_cost"].mean())}
    )
    return columns

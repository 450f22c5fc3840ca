"""The replay-buffer loop of the paper's Algorithm 2 (TD3 and SAC agents), on TorchRL's ``Collector`` and buffer.

:func:`train_from_replay` repeats one iteration: collect a batch of ``n_envs`` episodes (``n_envs x max_steps``
frames), :func:`store` it, :func:`update_phase` (``updates_per_episode`` calls of the agent's public
:meth:`~hyperrl.agents.base.Agent.update` per new episode of the budget), evaluate when due, log the episodes'
rows, :func:`save_checkpoint`.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer

from hyperrl.agents.base import Agent
from hyperrl.envs import ParametricEnv
from hyperrl.evaluation.rollouts import episode_sums
from hyperrl.nets.precision import precision_scope
from hyperrl.training.collection import BUFFER_KEYS, make_collector, make_replay_buffer, reset_if_mid_episode
from hyperrl.training.persistence import NewEpisodes, Progress, episode_rows, write_summary
from hyperrl.training.run import (
    RunPieces,
    TrainingRun,
    close_logs,
    evaluate_when_due,
    log_rows,
    open_logs,
    open_run_folder,
    restore_torch_rng,
    restore_training_state,
    save_run_state,
    show_progress,
)

__all__ = ["Pieces", "train_from_replay", "build_pieces", "store", "update_phase", "save_checkpoint"]


@dataclass
class Pieces(RunPieces):
    """The TorchRL pieces of Algorithm 2 beside the run's: the replay buffer and the collector."""

    buffer: TensorDictReplayBuffer
    collector: Collector


def train_from_replay(
    run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv, agent: Agent, checkpoint: dict[str, Any] | None
) -> dict[str, Any]:
    """Build the pieces (restoring the checkpoint's states), then Algorithm 2's loop over collections.

    Each iteration: collect ``n_envs`` episodes, :func:`store` them, :func:`update_phase`, evaluate when due, log
    the rows, :func:`save_checkpoint`; last, the summary.
    """
    pieces = build_pieces(run, env, eval_env, agent, checkpoint)
    progress, protocol = pieces.progress, run.protocol
    start = time.perf_counter() - progress.seconds
    with shut_down_at_exit(pieces):
        for data in pieces.collector:
            if protocol.spent(progress.episodes, progress.frames, env.max_steps) >= protocol.total_episodes:
                break
            iteration_start = time.perf_counter()
            episodes = store(run, pieces, data)
            (before, after) = episodes.spent
            losses = update_phase(run, pieces, after - before)
            evaluation = evaluate_when_due(eval_env, agent.actor, run.eval_seed, progress, protocol, episodes)
            progress.seconds = time.perf_counter() - start
            log_rows(pieces, episode_rows(episodes, losses, evaluation, progress))
            final = after >= protocol.total_episodes
            if progress.iteration % protocol.checkpoint_every == 0 or final:
                save_checkpoint(run, pieces)
            show_progress(pieces, after - before, data.numel(), time.perf_counter() - iteration_start)
            if final:
                break
    return write_summary(
        run.run_dir,
        env=run.config["env"].get("name"),
        agent=run.agent_name,
        seed=run.seed,
        progress=progress,
        protocol=protocol,
    )


# ---------------------------------------------------------------------------- build the pieces
def build_pieces(
    run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv, agent: Agent, checkpoint: dict[str, Any] | None
) -> Pieces:
    """Start writing the run folder and build the optimisers, buffer, collector and loggers, restoring a checkpoint.

    The order is part of the RNG stream: the random-policy reference runs on its own stream, and a resumed
    run restores the RNG states around the collector's construction-time reset exactly as the first run had them.
    """
    protocol = run.protocol
    wandb = open_run_folder(run, checkpoint)
    optimizers = agent.optimizers()
    buffer = make_replay_buffer(protocol.buffer_size, protocol.batch_size, run.device)
    progress = Progress()
    if checkpoint is not None:
        progress = restore_training_state(checkpoint, agent, optimizers)
        buffer.load_state_dict(checkpoint["buffer"])
    metrics, bar = open_logs(run, eval_env, progress, wandb, resumed=checkpoint is not None)
    if checkpoint is not None and not run.reset_at_each_iter:
        # The iteration after the checkpoint continues from the envs' last reset: replay it as the
        # collector's construction-time reset, from the env generator's state just before it.
        env.set_rng_state(checkpoint["rng"]["env_at_reset"])
    frames_per_batch = protocol.n_envs * env.max_steps
    collector = make_collector(
        env,
        agent.exploration_policy,
        frames_per_batch,
        init_random_frames=max(0, protocol.warmup_iterations - progress.iteration) * frames_per_batch or None,
        reset_at_each_iter=run.reset_at_each_iter,
    )
    if checkpoint is not None:  # after the collector's construction-time reset, as in the first run
        restore_torch_rng(checkpoint["rng"], run.device)
        if run.reset_at_each_iter:
            env.set_rng_state(checkpoint["rng"]["env"])
    return Pieces(
        env=env, eval_env=eval_env, agent=agent, optimizers=optimizers, progress=progress, metrics=metrics,
        wandb=wandb, bar=bar, buffer=buffer, collector=collector,
    )  # fmt: skip


@contextmanager
def shut_down_at_exit(pieces: Pieces) -> Iterator[None]:
    """Close the bar, the collector and the W&B run however the loop ends."""
    try:
        yield
    finally:
        pieces.collector.shutdown()
        close_logs(pieces)


# ---------------------------------------------------------------------------- the steps of an iteration
def store(run: TrainingRun, pieces: Pieces, data: TensorDictBase) -> NewEpisodes:
    """Put a collection's transitions into the replay buffer, count it, and sum up the episodes it finished."""
    progress = pieces.progress
    progress.iteration += 1
    progress.frames += data.numel()
    pieces.buffer.extend(data.reshape(-1).select(*BUFFER_KEYS))
    if not run.reset_at_each_iter:
        reset_if_mid_episode(pieces.collector, data)  # after a gyre goal or a KS divergence
    nxt = data["next"]
    sums, lengths, _ = episode_sums(
        torch.cat([nxt["reward"], nxt["state_cost"], nxt["action_cost"]], dim=-1),
        nxt["done"].squeeze(-1),
    )
    frames_before, steps = progress.frames - data.numel(), pieces.env.max_steps
    episodes = NewEpisodes(sums, lengths, first=progress.episodes, frames_before=frames_before)
    progress.episodes += episodes.count
    spent = run.protocol.spent
    episodes.budget = (spent(episodes.first, frames_before, steps), spent(progress.episodes, progress.frames, steps))
    return episodes


def update_phase(run: TrainingRun, pieces: Pieces, new_episodes: int) -> tuple[float | None, float | None]:
    """``updates_per_episode`` gradient updates per new episode of the budget (finished, or of frames under
    ``budget: frames``), after the warm-up and once a batch is stored.

    Returns the mean critic and actor losses (``None`` without updates). A non-finite critic loss stops the run.
    """
    progress, protocol, agent = pieces.progress, run.protocol, pieces.agent
    critic_losses, actor_losses = [], []
    if progress.iteration > protocol.warmup_iterations and len(pieces.buffer) >= protocol.batch_size:
        for _ in range(protocol.updates_per_episode * new_episodes):
            progress.updates += 1
            update_actor = progress.updates % agent.config.policy_delay == 0
            with precision_scope(run.precision, run.device.type):
                critic, actor = agent.update(pieces.optimizers, pieces.buffer.sample(), update_actor)
            critic_losses.append(critic)
            if actor is not None:
                actor_losses.append(actor)
    critic_loss = float(torch.stack(critic_losses).mean()) if critic_losses else None
    actor_loss = float(torch.stack(actor_losses).mean()) if actor_losses else None
    if critic_loss is not None and not math.isfinite(critic_loss):
        raise FloatingPointError(f"critic loss became {critic_loss} at update {progress.updates}")
    return critic_loss, actor_loss


def save_checkpoint(run: TrainingRun, pieces: Pieces) -> None:
    """``actor.pt``, then ``checkpoint.pt`` with the replay buffer and the env's RNG states (:func:`save_run_state`)."""
    env = pieces.env
    save_run_state(
        run, pieces, pieces.buffer.state_dict(),
        rng={"env": env.get_rng_state(), "env_at_reset": env.rng_state_at_last_reset()},
        **({"params_source": str(run.config["params_source"])} if run.two_stage else {}),
    )  # fmt: skip

"""The SHAC loop (:mod:`hyperrl.agents.shac`): windows through the physics, in a run folder, with exact resume.

:func:`train_through_physics` is what :func:`hyperrl.training.train.train` runs for a SHAC agent, after the same checks,
resume decision and folder lock as every run. Read it top to bottom: build the pieces (:func:`build_pieces`,
restoring a checkpoint), then repeat SHAC's iteration over windows of ``h`` steps of ``N`` episodes:

1. :func:`~hyperrl.agents.shac.rollout_window` through the differentiable transition;
2. :func:`actor_step`: one gradient step of the actor on the window's return, the gradient norm clipped;
3. :func:`fit_value`: the value critic fit to the detached window's TD(lambda) targets, then the target update;
4. :func:`finish_episodes`: the episodes that ended go to ``metrics.csv`` and their rows start new ones;
5. :func:`~hyperrl.training.run.evaluate_when_due` (every ``eval_every`` episodes and after the last), checkpoint.

The run writes what every run writes (``config.yaml``, ``metrics.csv`` with a row per training episode,
``actor.pt``, ``checkpoint.pt``, ``summary.json``), so evaluation, reports, planners and robustness read it
unchanged. ``frames`` counts the transitions that belong to an episode; ``updates`` counts actor steps.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.envs import ExplorationType, set_exploration_type

from hyperrl.agents.shac import ShacAgent, WindowStart, rollout_window
from hyperrl.envs import ParametricEnv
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

__all__ = ["train_through_physics", "EpisodeRows", "actor_step", "fit_value"]


@dataclass
class EpisodeRows:
    """The ``N`` episodes the learner rolls through the physics: where each is, and its running sums."""

    state: torch.Tensor  # (N, state_dim)
    step_count: torch.Tensor  # (N,) steps taken in the episode
    params: torch.Tensor  # (N, params_dim)
    sums: torch.Tensor  # (N, 3): return, state cost, action cost so far

    @classmethod
    def started(cls, env: ParametricEnv) -> EpisodeRows:
        """``N`` new episodes from the env's reset (sampled mu, initial states, the KS burn-in)."""
        params = env.reset()["params"].reshape(env.n_envs, env.params_dim)
        state = env.state.reshape(env.n_envs, env.state_dim)
        zeros = torch.zeros(env.n_envs, 3, dtype=state.dtype, device=state.device)
        return cls(state, torch.zeros(env.n_envs, dtype=torch.long, device=state.device), params, zeros)

    @property
    def start(self) -> WindowStart:
        return WindowStart(self.state, self.step_count, self.params)

    def restart(self, env: ParametricEnv, ended: torch.Tensor) -> None:
        """New episodes in the rows ``ended`` ``(N,)``, from the env's partial reset (its own generator)."""
        mask = ended.reshape(*env.batch_size, 1)
        params = env.reset(TensorDict(_reset=mask, batch_size=env.batch_size))["params"].reshape(env.n_envs, -1)
        self.state = torch.where(ended[:, None], env.state.reshape(env.n_envs, env.state_dim), self.state)
        self.params = torch.where(ended[:, None], params, self.params)
        self.step_count = torch.where(ended, 0, self.step_count)
        self.sums = torch.where(ended[:, None], 0.0, self.sums)

    def state_dict(self) -> dict[str, torch.Tensor]:
        return {"state": self.state, "step_count": self.step_count, "params": self.params, "sums": self.sums}


@dataclass
class Pieces(RunPieces):
    """The run's pieces, and the episode rows that stand in for a replay buffer."""

    rows: EpisodeRows


def train_through_physics(
    run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv, agent: ShacAgent, checkpoint: dict[str, Any] | None
) -> dict[str, Any]:
    """Train a SHAC agent: windows through the physics until ``total_episodes`` episodes have ended."""
    pieces = build_pieces(run, env, eval_env, agent, checkpoint)
    progress, protocol, config = pieces.progress, run.protocol, agent.config
    windows_per_checkpoint = math.ceil(env.max_steps / config.window) * protocol.checkpoint_every
    start = time.perf_counter() - progress.seconds
    try:
        while progress.episodes < protocol.total_episodes:
            window_start = time.perf_counter()
            with set_exploration_type(ExplorationType.RANDOM):  # a stochastic actor samples; tanh(loc) evaluates
                window = rollout_window(env, agent.window_actor, pieces.rows.start, config.window)
            progress.iteration += 1
            actor_loss = actor_step(agent, pieces.optimizers[0], window, progress)
            value_loss = fit_value(agent, pieces.optimizers[1], window)
            agent.target_updater.step()
            episodes = finish_episodes(pieces, window)
            evaluation = evaluate_when_due(eval_env, agent.actor, run.eval_seed, progress, protocol, episodes)
            progress.seconds = time.perf_counter() - start
            if episodes.count:
                log_rows(pieces, episode_rows(episodes, (value_loss, actor_loss), evaluation, progress))
            final = progress.episodes >= protocol.total_episodes
            if progress.iteration % windows_per_checkpoint == 0 or final:
                save_checkpoint(run, pieces)
            show_progress(pieces, episodes.count, int(window["alive"].sum()), time.perf_counter() - window_start)
    finally:
        close_logs(pieces)
    return write_summary(
        run.run_dir, env=run.config["env"].get("name"), agent=run.agent_name, seed=run.seed, progress=progress,
        protocol=protocol,
    )  # fmt: skip


def build_pieces(
    run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv, agent: ShacAgent, checkpoint: dict[str, Any] | None
) -> Pieces:
    """Write the config, build the optimisers and the episode rows, or restore all of them from the checkpoint.

    A fresh run starts ``N`` episodes from the env's reset; a resumed one takes the rows, the networks, the
    optimiser states and the torch and env RNG states of its checkpoint, and so continues exactly.
    """
    wandb = open_run_folder(run, checkpoint)
    optimizers = agent.optimizers()
    if checkpoint is None:
        rows, progress = EpisodeRows.started(env), Progress()
    else:
        progress = restore_training_state(checkpoint, agent, optimizers)
        rows = EpisodeRows(**{k: v.to(run.device) for k, v in checkpoint["buffer"]["rows"].items()})
        restore_torch_rng(checkpoint["rng"], run.device)
        env.set_rng_state(checkpoint["rng"]["env"])
    metrics, bar = open_logs(run, eval_env, progress, wandb, resumed=checkpoint is not None)
    return Pieces(
        env=env, eval_env=eval_env, agent=agent, optimizers=optimizers, progress=progress, metrics=metrics,
        wandb=wandb, bar=bar, rows=rows,
    )  # fmt: skip


def actor_step(
    agent: ShacAgent, optimizer: torch.optim.Optimizer, window: TensorDictBase, progress: Progress
) -> float | None:
    """One step of the actor on the window's loss, its gradient's norm clipped to ``grad_clip``.

    A gradient that is not finite (a state that blew up inside the window) is dropped, not stepped on;
    the return is ``None`` then, and the run goes on with the next window.
    """
    loss, _ = agent.loss.actor_loss(window)
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    params = [p for group in optimizer.param_groups for p in group["params"]]
    norm = torch.nn.utils.clip_grad_norm_(params, agent.config.grad_clip)
    if not (torch.isfinite(norm) and torch.isfinite(loss)):
        optimizer.zero_grad(set_to_none=True)
        return None
    optimizer.step()
    progress.updates += 1
    return float(loss.detach())


def fit_value(agent: ShacAgent, optimizer: torch.optim.Optimizer, window: TensorDictBase) -> float:
    """Fit the value critic to the window's TD(lambda) targets: ``critic_iterations`` passes of shuffled minibatches.

    Returns the mean minibatch loss. The targets come from the target net, before this fit, as in SHAC.
    """
    data = agent.loss.value_targets(window)
    config = agent.config
    size = max(1, math.ceil(data.shape[0] / config.critic_minibatches))
    losses = []
    for _ in range(config.critic_iterations):
        for index in torch.randperm(data.shape[0], device=data.device).split(size):
            loss = agent.loss.value_loss(data[index])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            losses.append(loss.detach())
    value_loss = float(torch.stack(losses).mean())
    if not math.isfinite(value_loss):
        raise FloatingPointError(f"the value critic's loss became {value_loss}")
    return value_loss


def finish_episodes(pieces: Pieces, window: TensorDictBase) -> NewEpisodes:
    """Add the window to each row's episode; sum up the episodes that ended and start new ones in their rows."""
    rows, progress, nxt = pieces.rows, pieces.progress, window["next"].detach()
    alive = window["alive"]
    parts = torch.cat([nxt["reward"], nxt["state_cost"], nxt["action_cost"]], dim=-1)
    rows.sums = rows.sums + (parts * alive[..., None]).sum(1)
    taken = alive.sum(1)
    last = (taken - 1).clamp(min=0)
    ended = (nxt["done"].squeeze(-1) & alive).any(1)
    rows.state = nxt["state"].gather(1, last[:, None, None].expand(-1, 1, rows.state.shape[-1])).squeeze(1)
    rows.step_count = rows.step_count + taken
    frames = int(taken.sum())
    progress.frames += frames
    episodes = NewEpisodes(
        rows.sums[ended].clone(), rows.step_count[ended].clone(), first=progress.episodes,
        frames_before=progress.frames - int(rows.step_count[ended].sum()),
    )  # fmt: skip
    progress.episodes += episodes.count
    if episodes.count:
        rows.restart(pieces.env, ended)
    return episodes


def save_checkpoint(run: TrainingRun, pieces: Pieces) -> None:
    """``actor.pt``, then ``checkpoint.pt`` at a window's end: the episodes in flight take the buffer's place."""
    save_run_state(run, pieces, {"rows": pieces.rows.state_dict()}, rng={"env": pieces.env.get_rng_state()})

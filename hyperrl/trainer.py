"""The training loop of the paper's Algorithm 2 (TD3 and SAC agents), on TorchRL parts, with checkpoints and resume.

Read :func:`train` top to bottom: it prepares the run (:func:`prepare_run`: every check, the resume
decision), builds the pieces (:func:`build_envs_and_agent`, :func:`open_checkpoint`, :func:`build_pieces`,
which restores a checkpoint's states), then repeats Algorithm 2's iteration: collect a batch of ``n_envs``
episodes, :func:`store` it, :func:`update_phase`, :func:`~hyperrl.evaluation.evaluate_when_due`, log its
:func:`~hyperrl.persistence.episode_rows`, :func:`save_checkpoint`; last, it writes the summary. Each step is
one function; the one gradient update is :func:`_update`.

What the steps use lives beside it, one module per job: the run's contract (:class:`~hyperrl.protocol.Protocol`,
:class:`~hyperrl.protocol.ConfigError`) in :mod:`hyperrl.protocol`; the collector and the replay buffer in
:mod:`hyperrl.collection`; the run folder's files (checkpoint, ``metrics.csv``, ``summary.json``) in
:mod:`hyperrl.persistence`; W&B and the progress bar in :mod:`hyperrl.loggers`. Their names stay importable
from here. A checkpoint between iterations holds everything needed to continue exactly: a resumed run on CPU
reproduces the uninterrupted one row for row.
"""

from __future__ import annotations

import json
import math
import time
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from torchrl.collectors import Collector
from torchrl.data import TensorDictReplayBuffer
from torchrl.envs import TransformedEnv

from hyperrl.agents import AGENTS, Agent, AgentConfig, Optimizers, build_agent
from hyperrl.collection import BUFFER_KEYS, make_collector, make_replay_buffer, reset_if_mid_episode
from hyperrl.dynamics._checks import check_seed, resolve_device
from hyperrl.envs import SYSTEMS, ParametricEnv
from hyperrl.envs import make_env as _make_env
from hyperrl.estimation import make_params_transform, parse_params_source
from hyperrl.evaluation import episode_sums, evaluate, evaluate_when_due
from hyperrl.loggers import WANDB_MODES, WandbRun, check_wandb_mode
from hyperrl.nets.precision import check_precision, precision_scope
from hyperrl.persistence import (
    CHECKPOINT,
    CHECKPOINT_KEYS,
    CHECKPOINT_VERSION,
    METRIC_COLUMNS,
    METRICS,
    SUMMARY,
    MetricsCSV,
    NewEpisodes,
    Progress,
    atomic_save,
    config_differences,
    episode_rows,
    finished_summary,
    load_checkpoint,
    recorded_config,
    remove_run,
    run_files,
    same_run,
    write_summary,
)
from hyperrl.protocol import ConfigError, Protocol
from hyperrl.run import (
    Run,
    RunPieces,
    close_logs,
    log_rows,
    open_logs,
    open_run_folder,
    restore_torch_rng,
    restore_training_state,
    save_run_state,
    show_progress,
)
from hyperrl.runlock import FolderInUse, RunFolderLock, check_unlocked
from hyperrl.shac import ShacAgent, build_shac_agent, check_differentiable
from hyperrl.shac_training import train_through_physics

__all__ = [
    "ConfigError",
    "Protocol",
    "load_checkpoint",
    "CHECKPOINT_VERSION",
    "train",
    "make_env",
    "evaluate",
    "episode_sums",
    "METRIC_COLUMNS",
    "SYSTEMS",
    # and the names that lived here before protocol, collection, persistence and loggers took them over
    "BUFFER_KEYS",
    "CHECKPOINT",
    "CHECKPOINT_KEYS",
    "METRICS",
    "SUMMARY",
    "WANDB_MODES",
    "MetricsCSV",
    "Progress",
    "WandbRun",
    "make_collector",
    "reset_if_mid_episode",
]

# Private names of this module before persistence.py took them over (tests and old code import them from here).
_atomic_save, _same_run = atomic_save, same_run


# ---------------------------------------------------------------------------- the run and its pieces
@dataclass
class Pieces(RunPieces):
    """The TorchRL pieces of Algorithm 2 beside the run's: the replay buffer and the collector."""

    buffer: TensorDictReplayBuffer
    collector: Collector


# ---------------------------------------------------------------------------- Algorithm 2
def train(cfg: DictConfig | Mapping[str, Any], run_dir: str | Path, check_only: bool = False) -> dict[str, Any]:
    """Train ``cfg.agent`` on ``cfg.env`` under ``cfg.protocol``, writing everything to ``run_dir``.

    Returns a summary (also written to ``summary.json``). Raises :class:`ConfigError` for bad input,
    before any work is done, and for a ``run_dir`` another trainer holds (one writer per run folder,
    :mod:`hyperrl.runlock`). A failing write (no space, a file-size limit) raises ``OSError`` naming the
    file; the previous checkpoint and policy file stay intact, so the run resumes. ``check_only=True``
    stops after those checks (the checkpoint to resume from included) and writes nothing: ``train.py``
    checks every run of a command so, before it starts any.
    """
    # prepare the run: every check before any work, and the resume decision
    run = prepare_run(cfg, Path(run_dir))
    if run.finished is not None:
        return run.finished
    env, eval_env, agent = build_envs_and_agent(run)
    checkpoint = open_checkpoint(run)
    if check_only:
        return {"checked": True, "resume": checkpoint is not None}
    with hold_run_folder(run.run_dir):
        if run.overwrite:
            remove_run(run.run_dir)
        if isinstance(agent, ShacAgent):  # learning through the physics: windows instead of a replay buffer
            return train_through_physics(run, env, eval_env, agent, checkpoint)
        return _train(run, env, eval_env, agent, checkpoint)


def _train(
    run: Run, env: ParametricEnv, eval_env: ParametricEnv, agent: Agent, checkpoint: dict[str, Any] | None
) -> dict[str, Any]:
    """Build the pieces (restoring the checkpoint's states), then Algorithm 2's loop over collections."""
    pieces = build_pieces(run, env, eval_env, agent, checkpoint)
    progress, protocol = pieces.progress, run.protocol
    start = time.perf_counter() - progress.seconds
    with shut_down_at_exit(pieces):
        for data in pieces.collector:
            if progress.episodes >= protocol.total_episodes:
                break
            iteration_start = time.perf_counter()
            episodes = store(run, pieces, data)
            losses = update_phase(run, pieces, episodes.count)
            evaluation = evaluate_when_due(eval_env, agent.actor, run.eval_seed, progress, protocol, episodes)
            progress.seconds = time.perf_counter() - start
            log_rows(pieces, episode_rows(episodes, losses, evaluation, progress))
            final = progress.episodes >= protocol.total_episodes
            if progress.iteration % protocol.checkpoint_every == 0 or final:
                save_checkpoint(run, pieces)
            show_progress(pieces, episodes.count, data.numel(), time.perf_counter() - iteration_start)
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


# ---------------------------------------------------------------------------- prepare the run
def prepare_run(cfg: DictConfig | Mapping[str, Any], run_dir: Path) -> Run:
    """Every check that needs no env, and whether to resume (:func:`decide_resume`)."""
    config = _resolved(cfg)
    try:
        device = resolve_device(config.get("device", "auto"))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    agent_cfg = dict(config.get("agent") or {})
    agent_name = agent_cfg.pop("name", None)
    if agent_name not in AGENTS:
        raise ConfigError(f"unknown agent {agent_name!r}; choose one of {sorted(AGENTS)}")
    try:
        protocol = Protocol(**dict(config.get("protocol") or {}))
    except TypeError as err:
        raise ConfigError(f"protocol: {err}") from None
    protocol.validate()
    check_wandb_mode(config.get("logger", {}).get("wandb", {}))
    try:
        precision = check_precision(config.get("precision", "fp32"))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    try:
        parse_params_source(str(config.get("params_source", "true")))
    except ValueError as err:
        raise ConfigError(f"params_source: {err}") from None
    try:
        seed = check_seed(config.get("seed", 0))  # torch.manual_seed and numpy's seeding take no other
    except ValueError as err:
        raise ConfigError(str(err)) from None
    run = Run(config, run_dir, device, agent_name, agent_cfg, protocol, precision, seed, False)
    try:  # a folder another trainer writes to is refused before any of its files is read
        check_unlocked(run_dir)
    except FolderInUse as err:
        raise ConfigError(str(err)) from None
    run.resume, run.finished = decide_resume(run, config)
    return run


RESUME_VALUES = (True, False, "auto")


def decide_resume(run: Run, config: dict[str, Any]) -> tuple[bool, dict[str, Any] | None]:
    """Whether to resume, and the summary of a finished run to leave as it is: nothing is overwritten unasked.

    A folder holding a run of another configuration is refused whatever ``resume`` says, naming the keys that
    differ. The same configuration: ``resume=auto`` (the default) leaves a finished run as it is and continues
    an interrupted one, ``resume=true`` needs a checkpoint, ``resume=false`` needs a folder without one.
    ``overwrite=true`` has :func:`train` remove the folder's run as a whole, under the folder's lock.
    """
    resume, overwrite = config.get("resume", "auto"), config.get("overwrite", False)
    if resume not in RESUME_VALUES:
        raise ConfigError(f"resume must be true, false or auto, got {resume!r}")
    if overwrite not in (True, False):
        raise ConfigError(f"overwrite must be true or false, got {overwrite!r}")
    run_dir = run.run_dir
    if overwrite:
        if resume is True:
            raise ConfigError("overwrite=true starts the run over: it cannot resume (resume=true)")
        run.overwrite = True  # train() removes the old run once it holds the folder's lock
        return False, None
    files = run_files(run_dir)
    previous = recorded_config(run_dir)
    if files and previous is None and run.checkpoint_path not in files:
        names = ", ".join(path.name for path in files)
        raise ConfigError(f"{run_dir} holds {names} of a run without its config.yaml; overwrite=true removes them")
    if previous is not None and (differences := config_differences(previous, config)):
        state = "finished" if (run_dir / SUMMARY).exists() else "unfinished"
        raise ConfigError(
            f"{run_dir} holds a {state} run of another configuration ({'; '.join(differences)}): "
            "choose another folder, or overwrite=true to remove that run"
        )
    finished = finished_summary(run_dir)
    has_checkpoint = run.checkpoint_path.exists()
    if resume is False and (finished is not None or has_checkpoint):
        state = "a finished" if finished is not None else "an interrupted"
        raise ConfigError(
            f"resume=false but {run_dir} holds {state} run of this configuration: resume=auto "
            f"{'leaves it as it is' if finished is not None else 'continues it'}, overwrite=true starts it over"
        )
    if finished is not None:  # resume=true or auto on a finished run: nothing to do
        return has_checkpoint, finished
    if resume is True and not has_checkpoint:
        raise ConfigError(f"resume=true but there is no {CHECKPOINT} in {run_dir}")
    return has_checkpoint, None


@contextmanager
def hold_run_folder(run_dir: Path) -> Iterator[None]:
    """Create ``run_dir`` and hold its lock (:class:`~hyperrl.runlock.RunFolderLock`) while the block runs.

    A second trainer on the folder is refused with a :class:`ConfigError` naming the folder and the holder's pid.
    """
    run_dir.mkdir(parents=True, exist_ok=True)
    try:
        lock = RunFolderLock(run_dir).__enter__()
    except FolderInUse as err:
        raise ConfigError(str(err)) from None
    try:
        yield
    finally:
        lock.__exit__(None, None, None)


def _resolved(cfg: DictConfig | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return json.loads(json.dumps(cfg))


def make_env(
    env_cfg: Mapping[str, Any], *, batch_size: int, seed: int, device: torch.device, max_steps: int | None = None
) -> ParametricEnv:
    """:func:`hyperrl.envs.make_env`, with bad input reported as :class:`ConfigError`."""
    try:
        return _make_env(env_cfg, batch_size=batch_size, seed=seed, device=device, max_steps=max_steps)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def build_envs_and_agent(run: Run) -> tuple[ParametricEnv, ParametricEnv, Agent | ShacAgent]:
    """The seeded training env (``n_envs`` episodes at a time), the evaluation env and the agent, checked together.

    Seeds torch first: the agent's initial weights follow from the run's seed. A SHAC agent rolls its own
    ``rollout_envs`` episodes through the physics, on the true mu, and needs the system's transition.
    """
    protocol = run.protocol
    torch.manual_seed(run.seed)
    try:
        agent_config = AgentConfig.from_mapping(AGENTS[run.agent_name], run.agent_cfg)
        shac = agent_config.algorithm == "shac"
        if shac and _two_stage(run):
            source = run.config["params_source"]
            raise ValueError(f"params_source={source}: shac trains on the true mu (params_source=true)")
        env, eval_env = (
            make_env(run.config["env"], batch_size=n, seed=seed, device=run.device, max_steps=protocol.max_steps)
            for n, seed in (
                (agent_config.rollout_envs if shac else protocol.n_envs, run.seed),
                (protocol.eval_episodes, run.eval_seed),
            )
        )
        if shac:
            check_differentiable(env, run.config["env"].get("name") or run.config["env"].get("system"))
            agent = build_shac_agent(run.agent_name, env, agent_config, device=run.device, precision=run.precision)
        else:
            agent = build_agent(run.agent_name, env, agent_config, device=run.device, precision=run.precision)
            env, eval_env = with_params_source(run, env, eval_env)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    protocol.validate(episode_steps=env.max_steps, policy_delay=int(agent.config.policy_delay))
    return env, eval_env, agent


def _two_stage(run: Run) -> bool:
    return str(run.config.get("params_source", "true")) != "true"


def with_params_source(run: Run, env: ParametricEnv, eval_env: ParametricEnv) -> tuple[Any, Any]:
    """The training and evaluation envs wrapped in the ``params_source`` transform (as they are for ``true``).

    Two-stage training: the policy learns from what it would see in deployment (noisy or estimated mu); the
    dynamics, the rewards and the replay buffer's ``true_params`` keep the true mu. The noise of the
    evaluation env has its own seed (the evaluation seed), that of the training env the run's.
    """
    source = str(run.config.get("params_source", "true"))
    if source == "true":
        return env, eval_env
    # Parsed again rather than kept from prepare_run: loading a learned estimator builds its MLP, whose init
    # draws from torch's RNG at this point of the seeded run, and the committed two-stage runs re-run with it.
    spec = parse_params_source(source)
    env_cfg = run.config["env"]
    wrapped = (
        TransformedEnv(base, make_params_transform(spec, env_cfg, seed=seed, starts=False))
        for base, seed in ((env, run.seed), (eval_env, run.eval_seed))
    )
    return tuple(wrapped)  # type: ignore[return-value]


def open_checkpoint(run: Run) -> dict[str, Any] | None:
    """The checkpoint to resume from (``None`` for a fresh run), checked against the config; sets the collector mode.

    A run keeps the collection mode it started with: ``run.config["collector"]["reset_at_each_iter"]`` is the
    checkpoint's. Configs made before the option hold no ``collector`` section: they ran with a reset at each
    iteration, and so they re-run.
    """
    checkpoint = load_checkpoint(run.checkpoint_path, run.device) if run.resume else None
    if checkpoint is not None and (differences := config_differences(checkpoint["config"], run.config)):
        raise ConfigError(
            f"cannot resume: {run.checkpoint_path} holds a run of another configuration ({'; '.join(differences)})"
        )
    mode_source = checkpoint["config"] if checkpoint is not None else run.config
    reset_at_each_iter = (mode_source.get("collector") or {}).get("reset_at_each_iter", True)
    if not isinstance(reset_at_each_iter, bool):
        raise ConfigError(f"collector.reset_at_each_iter must be true or false, got {reset_at_each_iter!r}")
    run.config["collector"] = {**(run.config.get("collector") or {}), "reset_at_each_iter": reset_at_each_iter}
    return checkpoint


# ---------------------------------------------------------------------------- build the pieces
def build_pieces(
    run: Run, env: ParametricEnv, eval_env: ParametricEnv, agent: Agent, checkpoint: dict[str, Any] | None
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
def store(run: Run, pieces: Pieces, data: TensorDictBase) -> NewEpisodes:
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
    episodes = NewEpisodes(sums, lengths, first=progress.episodes, frames_before=progress.frames - data.numel())
    progress.episodes += episodes.count
    return episodes


def update_phase(run: Run, pieces: Pieces, new_episodes: int) -> tuple[float | None, float | None]:
    """``updates_per_episode`` gradient updates per finished episode, after the warm-up and once a batch is stored.

    Returns the mean critic and actor losses (``None`` without updates). A non-finite critic loss stops the run.
    """
    progress, protocol, agent = pieces.progress, run.protocol, pieces.agent
    critic_losses, actor_losses = [], []
    if progress.iteration > protocol.warmup_iterations and len(pieces.buffer) >= protocol.batch_size:
        for _ in range(protocol.updates_per_episode * new_episodes):
            progress.updates += 1
            update_actor = progress.updates % agent.config.policy_delay == 0
            with precision_scope(run.precision, run.device.type):
                critic, actor = _update(agent, pieces.optimizers, pieces.buffer.sample(), update_actor)
            critic_losses.append(critic)
            if actor is not None:
                actor_losses.append(actor)
    critic_loss = float(torch.stack(critic_losses).mean()) if critic_losses else None
    actor_loss = float(torch.stack(actor_losses).mean()) if actor_losses else None
    if critic_loss is not None and not math.isfinite(critic_loss):
        raise FloatingPointError(f"critic loss became {critic_loss} at update {progress.updates}")
    return critic_loss, actor_loss


def _step(optimizer: torch.optim.Optimizer, loss: torch.Tensor) -> None:
    optimizer.zero_grad(set_to_none=True)
    loss.backward()
    optimizer.step()


def _update(
    agent: Agent, optimizers: Optimizers, batch: TensorDictBase, update_actor: bool
) -> tuple[torch.Tensor, torch.Tensor | None]:
    """One gradient step of the critics, then, if ``update_actor``, of the policy terms and the targets.

    The policy losses are computed after the critic step, as in Fujimoto et al.'s TD3 (and CleanRL's
    SAC); TD3 updates the actor every ``policy_delay``-th call, SAC (``policy_delay=1``) its actor and
    entropy coefficient at every call.
    """
    critic_loss = agent.critic_loss(batch)
    _step(optimizers.critic, critic_loss)
    if not update_actor:
        return critic_loss.detach(), None
    policy_losses = agent.policy_losses(batch)
    for term, loss in policy_losses.items():  # disjoint parameters: each term's graph reaches only its own
        _step(getattr(optimizers, term), loss)
    agent.target_updater.step()
    return critic_loss.detach(), policy_losses["actor"].detach()


def save_checkpoint(run: Run, pieces: Pieces) -> None:
    """``actor.pt``, then ``checkpoint.pt`` with the replay buffer and the env's RNG states (:func:`save_run_state`)."""
    env = pieces.env
    save_run_state(
        run, pieces, pieces.buffer.state_dict(),
        rng={"env": env.get_rng_state(), "env_at_reset": env.rng_state_at_last_reset()},
        **({"params_source": str(run.config["params_source"])} if _two_stage(run) else {}),
    )  # fmt: skip

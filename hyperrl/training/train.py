"""Train an agent: every check before any work, the resume decision, then the agent family's training loop.

Read :func:`train` top to bottom: :func:`prepare_run` (every check that needs no env, and :func:`decide_resume`),
:func:`build_envs_and_agent`, :func:`open_checkpoint`, then the loop of the agent's family under the run folder's
lock: the replay-buffer loop of the paper's Algorithm 2 for TD3 and SAC agents
(:func:`~hyperrl.training.replay_loop.train_from_replay`), SHAC's windows through the physics
(:func:`~hyperrl.training.physics_loop.train_through_physics`), or DAgger's imitation of the system's MPC
(:func:`~hyperrl.training.imitation_loop.train_by_imitation`). A checkpoint between iterations holds everything
needed to continue exactly: a resumed run on CPU reproduces the uninterrupted one row for row.
"""

from __future__ import annotations

import json
from collections.abc import Iterator, Mapping
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from torchrl.envs import TransformedEnv

from hyperrl.agents.base import Agent, build_agent
from hyperrl.agents.config import AGENTS, AgentConfig
from hyperrl.agents.dagger import DaggerAgent, build_dagger_agent, check_plannable
from hyperrl.agents.policy import warm_start
from hyperrl.agents.shac import ShacAgent, build_shac_agent, check_differentiable, with_system_window
from hyperrl.common.checks import check_seed, resolve_device
from hyperrl.common.errors import ConfigError
from hyperrl.common.run_folder import CHECKPOINT_FILE, SUMMARY_FILE
from hyperrl.envs import ParametricEnv, make_env, resolve_system
from hyperrl.estimation import make_params_transform, parse_params_source
from hyperrl.nets.precision import check_precision
from hyperrl.training.imitation_loop import train_by_imitation
from hyperrl.training.lock import FolderInUse, RunFolderLock, check_unlocked
from hyperrl.training.loggers import check_wandb_mode
from hyperrl.training.persistence import (
    config_differences,
    finished_summary,
    load_checkpoint,
    recorded_config,
    remove_run,
    run_files,
)
from hyperrl.training.physics_loop import train_through_physics
from hyperrl.training.protocol import Protocol
from hyperrl.training.replay_loop import train_from_replay
from hyperrl.training.run import TrainingRun

__all__ = ["train", "prepare_run", "system_window", "decide_resume", "build_envs_and_agent", "open_checkpoint"]


def train(cfg: DictConfig | Mapping[str, Any], run_dir: str | Path, check_only: bool = False) -> dict[str, Any]:
    """Train ``cfg.agent`` on ``cfg.env`` under ``cfg.protocol``, writing everything to ``run_dir``.

    Returns a summary (also written to ``summary.json``). Raises :class:`ConfigError` for bad input,
    before any work is done, and for a ``run_dir`` another trainer holds (one writer per run folder,
    :mod:`hyperrl.training.lock`). A failing write (no space, a file-size limit) raises ``OSError`` naming the
    file; the previous checkpoint and policy file stay intact, so the run resumes. ``check_only=True``
    stops after those checks (the checkpoint to resume from included) and writes nothing: ``train.py``
    checks every run of a command so, before it starts any.
    """
    # prepare the run: every check before any work, and the resume decision
    run = prepare_run(cfg, Path(run_dir))
    if run.finished is not None:
        return run.finished
    env, eval_env, agent = build_envs_and_agent(run)
    if run.protocol.budget != "episodes" and isinstance(agent, (DaggerAgent, ShacAgent)):
        raise ConfigError(
            f"protocol.budget={run.protocol.budget} is for the replay-buffer agents (TD3 and SAC kinds); "
            f"{run.agent_name} counts its budget in episodes"
        )
    checkpoint = open_checkpoint(run)
    if check_only:
        return {"checked": True, "resume": checkpoint is not None}
    with hold_run_folder(run.run_dir):
        if run.overwrite:
            remove_run(run.run_dir)
        if isinstance(agent, DaggerAgent):  # imitation of the system's MPC: labelled episodes, a regression
            return train_by_imitation(run, env, eval_env, agent, checkpoint)
        if isinstance(agent, ShacAgent):  # learning through the physics: windows instead of a replay buffer
            return train_through_physics(run, env, eval_env, agent, checkpoint)
        return train_from_replay(run, env, eval_env, agent, checkpoint)


# ---------------------------------------------------------------------------- prepare the run
def prepare_run(cfg: DictConfig | Mapping[str, Any], run_dir: Path) -> TrainingRun:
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
    if (window := system_window(config, agent_name, agent_cfg)) is not None:
        config["agent"]["window"] = agent_cfg["window"] = window  # recorded as the number the run uses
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
    run = TrainingRun(config, run_dir, device, agent_name, agent_cfg, protocol, precision, seed, False)
    try:  # a folder another trainer writes to is refused before any of its files is read
        check_unlocked(run_dir)
    except FolderInUse as err:
        raise ConfigError(str(err)) from None
    run.resume, run.finished = decide_resume(run, config)
    fresh = not run.resume and run.finished is None  # a resumed run's actor comes from its checkpoint
    if fresh and (init_actor := config.get("init_actor")) is not None and not Path(init_actor).exists():
        raise ConfigError(f"init_actor={init_actor}: no such file or folder")
    return run


def system_window(config: Mapping[str, Any], agent_name: str, agent_cfg: Mapping[str, Any]) -> int | None:
    """The window a SHAC agent's ``window: null`` stands for: its system's ``shac_window``; ``None`` otherwise.

    Resolved here, before the config is compared with a folder's run (:func:`decide_resume`) and recorded
    (``config.yaml``, the checkpoint, ``actor.pt``): a run's files say which window it used, a run recorded with
    the number (the SHAC study's) is the run that ``window: null`` now describes, and a run keeps its window if
    its system's default changes. Input this cannot read is left to :func:`build_envs_and_agent` to report.

    Example:
        >>> ks = {"env": {"system": "ks"}}
        >>> system_window(ks, "shac", {}), system_window(ks, "shac", {"window": 8}), system_window(ks, "td3", {})
        (128, None, None)
    """
    try:
        agent = AgentConfig.from_mapping(AGENTS[agent_name], agent_cfg)
        system = resolve_system((config.get("env") or {}).get("system"))
    except ValueError:
        return None
    return with_system_window(agent, system).window if agent.algorithm == "shac" and agent.window is None else None


RESUME_VALUES = (True, False, "auto")


def decide_resume(run: TrainingRun, config: dict[str, Any]) -> tuple[bool, dict[str, Any] | None]:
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
        state = "finished" if (run_dir / SUMMARY_FILE).exists() else "unfinished"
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
        raise ConfigError(f"resume=true but there is no {CHECKPOINT_FILE} in {run_dir}")
    return has_checkpoint, None


@contextmanager
def hold_run_folder(run_dir: Path) -> Iterator[None]:
    """Create ``run_dir`` and hold its lock (:class:`~hyperrl.training.lock.RunFolderLock`) while the block runs.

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


def make_checked_env(
    env_cfg: Mapping[str, Any], *, batch_size: int, seed: int, device: torch.device, max_steps: int | None = None
) -> ParametricEnv:
    """:func:`hyperrl.envs.make_env`, with bad input reported as :class:`ConfigError`."""
    try:
        return make_env(env_cfg, batch_size=batch_size, seed=seed, device=device, max_steps=max_steps)
    except ValueError as err:
        raise ConfigError(str(err)) from None


def build_envs_and_agent(run: TrainingRun) -> tuple[ParametricEnv, ParametricEnv, Agent | ShacAgent | DaggerAgent]:
    """The seeded training env (``n_envs`` episodes at a time), the evaluation env and the agent, checked together.

    Seeds torch first: the agent's initial weights follow from the run's seed. A SHAC agent rolls its own
    ``rollout_envs`` episodes through the physics, on the true mu, and needs the system's transition.
    A DAgger agent needs it too (its MPC teacher plans through it), and learns on the true mu as well.
    ``init_actor`` starts a fresh run's actor from another run's policy (:func:`~hyperrl.agents.policy.warm_start`).
    """
    protocol = run.protocol
    torch.manual_seed(run.seed)
    try:
        agent_config = AgentConfig.from_mapping(AGENTS[run.agent_name], run.agent_cfg)
        shac = agent_config.algorithm == "shac"
        if shac and run.two_stage:
            source = run.config["params_source"]
            raise ValueError(f"params_source={source}: shac trains on the true mu (params_source=true)")
        env, eval_env = (
            make_checked_env(
                run.config["env"], batch_size=n, seed=seed, device=run.device, max_steps=protocol.max_steps
            )
            for n, seed in (
                (agent_config.rollout_envs if shac else protocol.n_envs, run.seed),
                (protocol.eval_episodes, run.eval_seed),
            )
        )
        if shac:
            check_differentiable(env, run.config["env"].get("name") or run.config["env"].get("system"))
            agent = build_shac_agent(run.agent_name, env, agent_config, device=run.device, precision=run.precision)
        elif agent_config.algorithm == "dagger":  # its MPC teacher plans through the transition, on the true mu
            if run.two_stage:
                raise ValueError(f"params_source={run.config['params_source']}: dagger trains on the true mu")
            check_plannable(env, run.config["env"].get("name") or run.config["env"].get("system"))
            agent = build_dagger_agent(run.agent_name, env, agent_config, device=run.device, precision=run.precision)
        else:
            agent = build_agent(run.agent_name, env, agent_config, device=run.device, precision=run.precision)
            env, eval_env = with_params_source(run, env, eval_env)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    if (init_actor := run.config.get("init_actor")) is not None and not run.resume:  # a resumed run loads its own
        try:
            warm_start(agent, init_actor)
        except (ValueError, FileNotFoundError) as err:
            raise ConfigError(f"init_actor: {err}") from None
    protocol.validate(episode_steps=env.max_steps, policy_delay=int(agent.config.policy_delay))
    return env, eval_env, agent


def with_params_source(run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv) -> tuple[Any, Any]:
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


def open_checkpoint(run: TrainingRun) -> dict[str, Any] | None:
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

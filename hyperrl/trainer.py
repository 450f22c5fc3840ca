"""The training loop of the paper's Algorithm 2 (TD3 and SAC agents), on TorchRL parts, with checkpoints and resume.

Read :func:`train` top to bottom: validate, build, (resume), then repeat {collect a batch of
episodes, update, evaluate, log, checkpoint}. Each collection is ``n_envs`` parallel episodes of the
batched env, reset at each iteration, so that a checkpoint between iterations holds everything
needed to continue exactly: a resumed run on CPU reproduces the uninterrupted one row for row.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import time
import uuid
from collections.abc import Mapping
from dataclasses import asdict, dataclass, field, fields
from pathlib import Path
from typing import Any

import torch
from omegaconf import DictConfig, OmegaConf
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase
from tqdm.auto import tqdm

from hyperrl.agents import AGENTS, Agent, Optimizers, build_agent, env_dims
from hyperrl.dynamics._checks import resolve_device
from hyperrl.envs import SYSTEMS, ParametricEnv
from hyperrl.envs import make_env as _make_env
from hyperrl.evaluation import episode_sums, eval_seed, evaluate
from hyperrl.nets.precision import check_precision, precision_scope
from hyperrl.policy import POLICY_FILE, policy_record, save_policy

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
]


METRIC_COLUMNS = [
    "episode",
    "frames",
    "return",
    "state_cost",
    "action_cost",
    "length",
    "eval_return_mean",
    "eval_return_std",
    "critic_loss",
    "actor_loss",
    "updates",
    "seconds",
]
CHECKPOINT = "checkpoint.pt"
# The format of what train() writes to checkpoint.pt, stored in it as "version". Bump it with any change that
# an older trainer could not resume from. A checkpoint without the key predates the key: the format is 1.
CHECKPOINT_VERSION = 1
CHECKPOINT_KEYS = ("config", "loss", "optimizers", "buffer", "rng", "progress")
METRICS = "metrics.csv"
SUMMARY = "summary.json"
# Keys a transition needs for TD3; the rest (costs, init flags) is logged, not stored.
BUFFER_KEYS = (
    "observation",
    "params",
    "action",
    ("next", "observation"),
    ("next", "params"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


class ConfigError(ValueError):
    """Bad user input, reported in one line before any work starts."""


@dataclass
class Protocol:
    """How long to train and how often to evaluate (``conf/protocol/*.yaml``)."""

    name: str = "quick"  # the defaults are conf/protocol/quick.yaml's
    total_episodes: int = 200
    warmup_episodes: int = 10
    eval_every: int = 20
    eval_episodes: int = 100
    n_envs: int = 10
    batch_size: int = 128
    updates_per_episode: int = 50
    buffer_size: int = 200_000
    checkpoint_every: int = 1
    max_steps: int | None = None  # shorter episodes than the env's default (smoke tests)

    @property
    def warmup_iterations(self) -> int:
        """Collections of ``n_envs`` random-action episodes: the warm-up rounded up to whole collections."""
        return math.ceil(self.warmup_episodes / self.n_envs)

    def planned_updates(self) -> int:
        """Gradient updates of a run whose episodes all last the full length (goals reached early change it)."""
        iterations = math.ceil(self.total_episodes / self.n_envs)
        return self.updates_per_episode * self.n_envs * max(0, iterations - self.warmup_iterations)

    def validate(self, episode_steps: int | None = None, policy_delay: int | None = None) -> None:
        """Reject a protocol under which a run would crash, or silently not learn or not evaluate.

        ``episode_steps`` (the env's episode length under this protocol, ``max_steps`` included) and the
        agent's ``policy_delay`` enable the checks that need them; :func:`train` passes both before any work.
        (An ``eval_every`` beyond ``total_episodes`` is fine: the last iteration always evaluates.)

        Example:
            >>> Protocol(name="smoke", total_episodes=6, warmup_episodes=2, n_envs=2, batch_size=16).validate(12, 2)
            >>> try:
            ...     Protocol(batch_size=500, buffer_size=100).validate()
            ... except ConfigError as err:
            ...     print(err)
            protocol.batch_size=500 exceeds protocol.buffer_size=100: the replay buffer can never hold a batch, \
so no gradient update would run
        """
        for f in fields(self):
            value, wanted = getattr(self, f.name), (str if f.name == "name" else int)
            if (value is None and f.name == "max_steps") or (isinstance(value, wanted) and not isinstance(value, bool)):
                continue
            kind = "a string" if wanted is str else "an integer" + (" or null" if f.name == "max_steps" else "")
            raise ConfigError(f"protocol.{f.name} must be {kind}, got {value!r} ({type(value).__name__})")
        positive = (
            "total_episodes",
            "eval_every",
            "eval_episodes",
            "n_envs",
            "batch_size",
            "buffer_size",
            "checkpoint_every",
        )
        for key in positive:
            if int(getattr(self, key)) < 1:
                raise ConfigError(f"protocol.{key} must be >= 1, got {getattr(self, key)}")
        if self.warmup_episodes < 0:
            raise ConfigError(f"protocol.warmup_episodes must be >= 0, got {self.warmup_episodes}")
        if self.updates_per_episode < 1:
            raise ConfigError(
                f"protocol.updates_per_episode must be >= 1, got {self.updates_per_episode}: "
                "without gradient updates the run would not learn"
            )
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"protocol.max_steps must be >= 1 or null, got {self.max_steps}")
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"protocol.batch_size={self.batch_size} exceeds protocol.buffer_size={self.buffer_size}: "
                "the replay buffer can never hold a batch, so no gradient update would run"
            )
        warmup = self.warmup_iterations * self.n_envs
        if warmup >= self.total_episodes:
            raise ConfigError(
                f"protocol.warmup_episodes={self.warmup_episodes} is collected as {self.warmup_iterations} "
                f"collection(s) of n_envs={self.n_envs} episodes, {warmup} episodes, which reaches "
                f"total_episodes={self.total_episodes}: the run would end before its first update"
            )
        if episode_steps is not None:
            # Updates start with the first collection after the warm-up, once the buffer holds a batch.
            first = (self.warmup_iterations + 1) * self.n_envs * episode_steps
            if first < self.batch_size:
                whole_run = math.ceil(self.total_episodes / self.n_envs) * self.n_envs * episode_steps
                consequence = (
                    f"the whole run collects at most {whole_run}, so it would make no gradient update"
                    if whole_run < self.batch_size
                    else "the first training collections would make no gradient update"
                )
                raise ConfigError(
                    f"protocol.batch_size={self.batch_size} needs more transitions than the warm-up and the first "
                    f"training collection gather ({self.warmup_iterations + 1} collections x n_envs={self.n_envs} "
                    f"x {episode_steps} steps = {first}): {consequence}; lower batch_size or raise warmup_episodes"
                )
        if policy_delay is not None and policy_delay > self.planned_updates():
            raise ConfigError(
                f"agent.policy_delay={policy_delay} exceeds the {self.planned_updates()} gradient updates of this "
                "protocol: the actor would never be updated"
            )


@dataclass
class Progress:
    """Counters that a checkpoint carries across a restart."""

    iteration: int = 0
    episodes: int = 0
    frames: int = 0
    updates: int = 0
    rows: int = 0
    seconds: float = 0.0
    evaluations: list[dict[str, float]] = field(default_factory=list)
    random_return: float | None = None
    wandb_id: str | None = None


# ---------------------------------------------------------------------------- building blocks
def make_env(
    env_cfg: Mapping[str, Any], *, batch_size: int, seed: int, device: torch.device, max_steps: int | None = None
) -> ParametricEnv:
    """:func:`hyperrl.envs.make_env`, with bad input reported as :class:`ConfigError`."""
    try:
        return _make_env(env_cfg, batch_size=batch_size, seed=seed, device=device, max_steps=max_steps)
    except ValueError as err:
        raise ConfigError(str(err)) from None


# ---------------------------------------------------------------------------- persistence
def _atomic_save(obj: Any, path: Path) -> None:
    """Write to a temporary file, fsync, then rename: a crash leaves the old checkpoint or the new one."""
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save(obj, fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)
    dir_fd = os.open(path.parent, os.O_RDONLY)
    try:
        os.fsync(dir_fd)
    finally:
        os.close(dir_fd)


def load_checkpoint(path: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Read ``checkpoint.pt``; a damaged one, or one of another format version, is a one-line :class:`ConfigError`.

    Only reads: the run folder is left as it is, so that a good copy can be put back.
    """
    remedy = "restore a good copy, or remove the file to start the run over"
    if path.stat().st_size == 0:
        raise ConfigError(f"{path} is empty (its write was cut off): {remedy}")
    try:
        checkpoint = torch.load(path, map_location=device, weights_only=False)
    except Exception as err:  # torch.load fails on damaged files with RuntimeError, EOFError, UnpicklingError, ...
        reason = " ".join(str(err).split()).split(". ")[0][:160]  # torch's first sentence says what failed
        raise ConfigError(f"{path} is damaged or truncated ({type(err).__name__}: {reason}): {remedy}") from None
    if not isinstance(checkpoint, dict) or not set(CHECKPOINT_KEYS) <= set(checkpoint):
        raise ConfigError(f"{path} is not a checkpoint written by hyperrl.trainer.train: {remedy}")
    version = checkpoint.get("version", 1)
    if version != CHECKPOINT_VERSION:
        raise ConfigError(
            f"{path} is in checkpoint format {version!r}, this trainer reads format {CHECKPOINT_VERSION}: resume it "
            "with the hyperrl version that wrote it, or remove the file to start the run over"
        )
    return checkpoint


class MetricsCSV:
    """``metrics.csv``, one row per training episode, truncated on resume to what the checkpoint saw."""

    def __init__(self, path: Path, keep_rows: int | None) -> None:
        self.path = path
        if keep_rows is None or not path.exists():
            with open(path, "w", newline="") as fh:
                csv.writer(fh).writerow(METRIC_COLUMNS)
        else:
            with open(path, newline="") as fh:
                lines = fh.readlines()[: keep_rows + 1]
            with open(path, "w", newline="") as fh:
                fh.writelines(lines)

    def append(self, rows: list[dict[str, Any]]) -> None:
        with open(self.path, "a", newline="") as fh:
            writer = csv.DictWriter(fh, METRIC_COLUMNS)
            for row in rows:
                writer.writerow({k: _fmt(row.get(k)) for k in METRIC_COLUMNS})
            fh.flush()
            os.fsync(fh.fileno())


def _fmt(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    return value


WANDB_MODES = ("offline", "online", "disabled")


class WandbRun:
    """Weights & Biases through TorchRL's ``WandbLogger``; offline by default, so no network is needed."""

    def __init__(self, cfg: Mapping[str, Any], run_dir: Path, config: dict, run_id: str | None) -> None:
        self.logger = None
        self.id = run_id
        mode = cfg.get("mode", "offline")
        if mode not in WANDB_MODES:
            raise ConfigError(f"logger.wandb.mode must be offline, online or disabled, got {mode!r}")
        if mode == "disabled":
            return
        os.environ.setdefault("WANDB_SILENT", "true")
        from torchrl.record.loggers.wandb import WandbLogger

        self.id = run_id or uuid.uuid4().hex[:8]
        self.logger = WandbLogger(
            exp_name=run_dir.name,
            offline=mode == "offline",
            save_dir=str(run_dir),
            project=cfg.get("project", "hyperrl"),
            id=self.id,
            resume="allow",
            config=config,
        )

    def log(self, rows: list[dict[str, Any]]) -> None:
        if self.logger is None:
            return
        for row in rows:
            for key, value in row.items():
                if key != "episode" and isinstance(value, int | float):
                    self.logger.log_scalar(key, float(value), step=int(row["episode"]))

    def close(self) -> None:
        if self.logger is not None:
            self.logger.experiment.finish()


# ---------------------------------------------------------------------------- the loop
def make_collector(
    env: EnvBase,
    policy: TensorDictModuleBase | None,
    frames_per_batch: int,
    init_random_frames: int | None = None,
    reset_at_each_iter: bool = True,
    **collector_options: Any,
) -> Collector:
    """The training ``Collector``: ``frames_per_batch`` frames per iteration.

    ``reset_at_each_iter=True`` resets every env at the start of each iteration, as TorchRL's option
    does. With ``False`` an iteration continues from the collector's own reset of the envs that ended
    at the previous iteration's last frame; the trainer resets the iterations that would start with an
    env mid-episode (:func:`reset_if_mid_episode`), so both modes collect whole, independent episodes, and
    ``False`` saves a KS burn-in per iteration (``benchmarks/collect.py``). ``collector_options`` go to
    the ``Collector`` as they are (``benchmarks/collect.py``: ``compile_policy``).

    The env goes in bare. TorchRL asks for an ``InitTracker`` by default (and would append one from
    v0.16), for recurrent policies and noise processes that restart with each episode; these
    feed-forward policies read no ``is_init``, and the ``TransformedEnv`` costs a tenth of a KS step at
    ``n_envs = 1`` (``benchmarks/collect.py``). Nor does it track trajectory ids: episodes are cut by
    their ``done`` flags, and the replay buffer samples transitions uniformly.

    Example:
        >>> from hyperrl.agents import build_agent
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[2], seed=0, max_steps=5)
        >>> agent = build_agent("td3", env, {"hidden": [8, 8]})
        >>> collector = make_collector(env, agent.exploration_policy, 10, reset_at_each_iter=False)
        >>> batch = next(iter(collector))
        >>> batch.shape, reset_if_mid_episode(collector, batch)  # both episodes ended at the last frame
        (torch.Size([2, 5]), False)
        >>> collector.shutdown()
    """
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        init_random_frames=init_random_frames,
        reset_at_each_iter=reset_at_each_iter,
        device=env.device,
        storing_device=env.device,
        auto_register_policy_transforms=False,
        track_traj_ids=False,
        **collector_options,
    )


def reset_if_mid_episode(collector: Collector, batch: TensorDictBase) -> bool:
    """Reset ``collector`` if an env of ``batch`` (``(n_envs, frames)``) was mid-episode at its last frame.

    For ``reset_at_each_iter=False``: then the next iteration starts with every env at a fresh episode,
    as with ``True``. Returns whether it reset.
    """
    if bool(batch["next", "done"][..., -1, :].all()):
        return False
    collector.reset()
    return True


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


def _code_version() -> str | None:
    """``git describe --always --dirty`` of the package's checkout: which code made the run (None outside git)."""
    try:
        done = subprocess.run(
            ["git", "describe", "--always", "--dirty"], cwd=Path(__file__).parent, capture_output=True, text=True,
            timeout=10,
        )  # fmt: skip
    except (OSError, subprocess.SubprocessError):
        return None
    return done.stdout.strip() or None if done.returncode == 0 else None


def _resolved(cfg: DictConfig | Mapping[str, Any]) -> dict[str, Any]:
    if isinstance(cfg, DictConfig):
        return OmegaConf.to_container(cfg, resolve=True)  # type: ignore[return-value]
    return json.loads(json.dumps(cfg))


def _same_run(previous: dict[str, Any], current: dict[str, Any]) -> bool:
    """Whether ``current`` describes the run recorded as ``previous``: same seed, same env, agent, protocol.

    A key that only one side has is a key added to (or dropped from) the configs since the run was made;
    it takes its default there, so only the keys both sides hold are compared.
    """
    if previous.get("seed") != current.get("seed"):
        return False
    if previous.get("precision", "fp32") != current.get("precision", "fp32"):
        return False
    for section in ("env", "agent", "protocol"):
        old, new = previous.get(section) or {}, current.get(section) or {}
        if any(old[k] != new[k] for k in old.keys() & new.keys()) or old.get("name") != new.get("name"):
            return False
    return True


def _finished_summary(run_dir: Path, config: dict[str, Any]) -> dict[str, Any] | None:
    """The summary of a finished run in ``run_dir`` (``None`` if there is none), refusing a foreign one."""
    summary_path, config_path = run_dir / SUMMARY, run_dir / "config.yaml"
    if not summary_path.exists():
        return None
    if config_path.exists():
        previous = OmegaConf.to_container(OmegaConf.load(config_path), resolve=True)
        if not _same_run(previous, config):
            raise ConfigError(f"{run_dir} holds a finished run of another configuration")
    return json.loads(summary_path.read_text()) | {"skipped": True}


def train(cfg: DictConfig | Mapping[str, Any], run_dir: str | Path, check_only: bool = False) -> dict[str, Any]:
    """Train ``cfg.agent`` on ``cfg.env`` under ``cfg.protocol``, writing everything to ``run_dir``.

    Returns a summary (also written to ``summary.json``). Raises :class:`ConfigError` for bad input,
    before any work is done. ``check_only=True`` stops after those checks (the checkpoint to resume
    from included) and writes nothing: ``train.py`` checks every run of a command so, before it starts any.
    """
    config = _resolved(cfg)
    run_dir = Path(run_dir)
    # ---- 1. validate everything that can be wrong before doing any work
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
    wandb_mode = config.get("logger", {}).get("wandb", {}).get("mode", "offline")
    if wandb_mode not in WANDB_MODES:
        raise ConfigError(f"logger.wandb.mode must be offline, online or disabled, got {wandb_mode!r}")
    try:
        precision = check_precision(config.get("precision", "fp32"))
    except ValueError as err:
        raise ConfigError(str(err)) from None
    seed = int(config.get("seed", 0))
    eval_env_seed = eval_seed(seed)
    checkpoint_path = run_dir / CHECKPOINT
    resume = config.get("resume", False)
    if resume not in (True, False, "auto"):
        raise ConfigError(f"resume must be true, false or auto, got {resume!r}")
    if resume == "auto":  # a study's runs: skip the finished ones, continue the interrupted ones
        finished = _finished_summary(run_dir, config)
        if finished is not None:
            return finished
        resume = checkpoint_path.exists()
    if resume and not checkpoint_path.exists():
        raise ConfigError(f"resume=true but there is no {CHECKPOINT} in {run_dir}")
    torch.manual_seed(seed)
    try:
        env = make_env(
            config["env"], batch_size=protocol.n_envs, seed=seed, device=device, max_steps=protocol.max_steps
        )
        eval_env = make_env(
            config["env"],
            batch_size=protocol.eval_episodes,
            seed=eval_env_seed,
            device=device,
            max_steps=protocol.max_steps,
        )
        agent = build_agent(agent_name, env, agent_cfg, device=device, precision=precision)
    except ValueError as err:
        raise ConfigError(str(err)) from None
    protocol.validate(episode_steps=env.max_steps, policy_delay=int(agent.config.policy_delay))
    checkpoint = load_checkpoint(checkpoint_path, device) if resume else None
    if checkpoint is not None and not _same_run(checkpoint["config"], config):
        raise ConfigError(f"resume=true: the config differs from the one of the run in {run_dir}")
    # A run keeps the collection mode it started with. Configs made before the option hold no
    # ``collector`` section: they ran with a reset at each iteration, and so they re-run.
    mode_source = checkpoint["config"] if checkpoint is not None else config
    reset_at_each_iter = (mode_source.get("collector") or {}).get("reset_at_each_iter", True)
    if not isinstance(reset_at_each_iter, bool):
        raise ConfigError(f"collector.reset_at_each_iter must be true or false, got {reset_at_each_iter!r}")
    config["collector"] = {**(config.get("collector") or {}), "reset_at_each_iter": reset_at_each_iter}
    if check_only:
        return {"checked": True, "resume": checkpoint is not None}
    run_dir.mkdir(parents=True, exist_ok=True)
    wandb_run = WandbRun(
        config.get("logger", {}).get("wandb", {}),
        run_dir,
        config,
        checkpoint["progress"]["wandb_id"] if checkpoint else None,
    )

    # ---- 2. build the TorchRL pieces
    (run_dir / "config.yaml").write_text(OmegaConf.to_yaml(OmegaConf.create(config)))
    steps = env.max_steps
    frames_per_batch = protocol.n_envs * steps
    warmup_iterations = math.ceil(protocol.warmup_episodes / protocol.n_envs)
    optimizers = agent.optimizers()
    buffer = TensorDictReplayBuffer(
        storage=LazyTensorStorage(protocol.buffer_size, device=device),
        batch_size=protocol.batch_size,
    )
    progress = Progress()
    if checkpoint is not None:
        agent.loss.load_state_dict(checkpoint["loss"])
        for opt, state in zip(optimizers, checkpoint["optimizers"], strict=True):
            opt.load_state_dict(state)
        buffer.load_state_dict(checkpoint["buffer"])
        progress = Progress(**checkpoint["progress"])
    progress.wandb_id = wandb_run.id
    metrics = MetricsCSV(run_dir / METRICS, keep_rows=progress.rows if checkpoint else None)
    if progress.random_return is None:
        # Its own RNG stream: the same random-policy reference for every agent, and no effect on training.
        with torch.random.fork_rng(devices=[device] if device.type == "cuda" else []):
            torch.manual_seed(seed + 20_000)
            progress.random_return = float(evaluate(eval_env, None, eval_env_seed)["return"].mean())
    if checkpoint is not None and not reset_at_each_iter:
        # The iteration after the checkpoint continues from the envs' last reset: replay it as the
        # collector's construction-time reset, from the env generator's state just before it.
        env.set_rng_state(checkpoint["rng"]["env_at_reset"])
    collector = make_collector(
        env,
        agent.exploration_policy,
        frames_per_batch,
        init_random_frames=max(0, warmup_iterations - progress.iteration) * frames_per_batch or None,
        reset_at_each_iter=reset_at_each_iter,
    )
    if checkpoint is not None:  # after the collector's construction-time reset, as in the first run
        torch.set_rng_state(checkpoint["rng"]["torch"])
        if device.type == "cuda" and checkpoint["rng"].get("cuda") is not None:
            torch.cuda.set_rng_state(checkpoint["rng"]["cuda"], device)
        if reset_at_each_iter:
            env.set_rng_state(checkpoint["rng"]["env"])

    # ---- 3. Algorithm 2: collect, update, evaluate, log, checkpoint
    bar = tqdm(
        total=protocol.total_episodes,
        initial=min(progress.episodes, protocol.total_episodes),
        desc=f"{config['env'].get('name', '')}/{agent_name}",
        unit="ep",
        disable=not config.get("logger", {}).get("progress", True),
        dynamic_ncols=True,
    )
    start = time.perf_counter() - progress.seconds
    try:
        for data in collector:
            if progress.episodes >= protocol.total_episodes:
                break
            t0 = time.perf_counter()
            progress.iteration += 1
            progress.frames += data.numel()
            buffer.extend(data.reshape(-1).select(*BUFFER_KEYS))
            if not reset_at_each_iter:
                reset_if_mid_episode(collector, data)  # after a gyre goal or a KS divergence
            nxt = data["next"]
            sums, lengths, _ = episode_sums(
                torch.cat([nxt["reward"], nxt["state_cost"], nxt["action_cost"]], dim=-1),
                nxt["done"].squeeze(-1),
            )
            n_new = sums.shape[0]
            critic_losses, actor_losses = [], []
            if progress.iteration > warmup_iterations and len(buffer) >= protocol.batch_size:
                for _ in range(protocol.updates_per_episode * n_new):
                    progress.updates += 1
                    with precision_scope(precision, device.type):
                        c, a = _update(
                            agent, optimizers, buffer.sample(), progress.updates % agent.config.policy_delay == 0
                        )
                    critic_losses.append(c)
                    if a is not None:
                        actor_losses.append(a)
            critic_loss = float(torch.stack(critic_losses).mean()) if critic_losses else None
            actor_loss = float(torch.stack(actor_losses).mean()) if actor_losses else None
            if critic_loss is not None and not math.isfinite(critic_loss):
                raise FloatingPointError(f"critic loss became {critic_loss} at update {progress.updates}")

            first_episode = progress.episodes
            progress.episodes += n_new
            eval_row: dict[str, float] = {}
            crossed = first_episode // protocol.eval_every < progress.episodes // protocol.eval_every
            final = progress.episodes >= protocol.total_episodes
            if n_new and (crossed or final):
                ev = evaluate(eval_env, agent.actor, eval_env_seed)
                eval_row = {
                    "eval_return_mean": float(ev["return"].mean()),
                    "eval_return_std": float(ev["return"].std(unbiased=False)),
                }
                progress.evaluations.append(
                    {"episode": progress.episodes, **eval_row, "eval_state_cost": float(ev["state_cost"].mean())}
                )
            progress.seconds = time.perf_counter() - start
            rows = []
            frames_before = progress.frames - data.numel()
            frames_at_end = (frames_before + torch.cumsum(lengths, 0)).tolist()
            for i, ((ret, state_cost, action_cost), length) in enumerate(
                zip(sums.tolist(), lengths.tolist(), strict=True)
            ):
                rows.append(
                    {
                        "episode": first_episode + i + 1,
                        "frames": frames_at_end[i],
                        "return": ret,
                        "state_cost": state_cost,
                        "action_cost": action_cost,
                        "length": length,
                        "critic_loss": critic_loss,
                        "actor_loss": actor_loss,
                        "updates": progress.updates,
                        "seconds": round(progress.seconds, 3),
                        **(eval_row if i == n_new - 1 else {}),
                    }
                )
            metrics.append(rows)
            wandb_run.log(rows)
            progress.rows += len(rows)
            if progress.iteration % protocol.checkpoint_every == 0 or final:
                # The policy file first: a kill between the two writes repeats this iteration on resume,
                # which rewrites it identically, so actor.pt is never older than the checkpoint.
                save_policy(
                    policy_record(
                        agent_name,
                        agent.config,
                        agent.actor,
                        env_dims(env),
                        config["env"],
                        seed=seed,
                        episodes=progress.episodes,
                        precision=precision,
                    ),
                    run_dir / POLICY_FILE,
                )
                _atomic_save(
                    {
                        "version": CHECKPOINT_VERSION,
                        "config": config,
                        "loss": agent.loss.state_dict(),
                        "optimizers": [opt.state_dict() for opt in optimizers],
                        "buffer": buffer.state_dict(),
                        "rng": {
                            "torch": torch.get_rng_state(),
                            "env": env.get_rng_state(),
                            "env_at_reset": env.rng_state_at_last_reset(),
                            "cuda": torch.cuda.get_rng_state(device) if device.type == "cuda" else None,
                        },
                        "progress": asdict(progress),
                    },
                    checkpoint_path,
                )
            bar.update(min(n_new, protocol.total_episodes - bar.n))
            last_eval = progress.evaluations[-1]["eval_return_mean"] if progress.evaluations else float("nan")
            bar.set_postfix(
                eval=f"{last_eval:.1f}",
                fps=f"{data.numel() / (time.perf_counter() - t0 + 1e-9):.0f}",
                updates=progress.updates,
            )
            if final:
                break
    finally:
        bar.close()
        collector.shutdown()
        wandb_run.close()

    summary = {
        "env": config["env"].get("name"),
        "agent": agent_name,
        "seed": seed,
        "episodes": progress.episodes,
        "frames": progress.frames,
        "updates": progress.updates,
        "seconds": round(progress.seconds, 2),
        "random_return": progress.random_return,
        "first_eval_return": progress.evaluations[0]["eval_return_mean"] if progress.evaluations else None,
        "final_eval_return": progress.evaluations[-1]["eval_return_mean"] if progress.evaluations else None,
        "evaluations": progress.evaluations,
        "protocol": asdict(protocol),
        "code": _code_version(),
    }
    tmp = run_dir / (SUMMARY + ".tmp")
    tmp.write_text(json.dumps(summary, indent=2))
    os.replace(tmp, run_dir / SUMMARY)  # its existence marks the run finished
    return summary


# The Hydra schemas of conf/ go into the ConfigStore whenever the trainer is imported, so that every composition
# of conf/config.yaml (train.py's, a test's, a notebook's) finds them. Last: the schemas are built from Protocol.
import hyperrl.config_schema  # noqa: E402, F401

"""What a training run leaves in its folder, and how it is written so that a kill at any moment loses nothing.

A run folder holds ``config.yaml`` (the resolved config, written first), ``metrics.csv`` (:class:`MetricsCSV`,
one row per training episode), ``actor.pt`` (:mod:`hyperrl.agents.policy`), ``checkpoint.pt`` (:func:`write_checkpoint`
and :func:`load_checkpoint`: everything needed to continue exactly, counters in :class:`Progress`) and, once the
run has finished, ``summary.json`` (:func:`write_summary`). Every file is replaced atomically
(``save_atomically``) or appended and fsynced, so a killed run resumes from its last checkpoint.
:func:`config_differences` and :func:`same_run` decide whether a folder's run is the one a config describes;
:func:`remove_run` removes a run as a whole (``overwrite=true``).
"""

from __future__ import annotations

import csv
import json
import math
import os
import shutil
import subprocess
from collections.abc import Sequence
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import torch
from omegaconf import OmegaConf

from hyperrl.agents.policy import CHECKPOINT_VERSION, read_checkpoint
from hyperrl.common.errors import ConfigError
from hyperrl.common.files import replacing, save_atomically, write_atomically
from hyperrl.common.machine import machine_record
from hyperrl.common.run_folder import CONFIG_FILE, RUN_FILES, SUMMARY_FILE
from hyperrl.training.protocol import Protocol

__all__ = [
    "METRIC_COLUMNS",
    "MetricsCSV",
    "NewEpisodes",
    "Progress",
    "config_differences",
    "episode_rows",
    "finished_summary",
    "load_checkpoint",
    "recorded_config",
    "remove_run",
    "run_files",
    "same_run",
    "write_checkpoint",
    "write_config",
    "write_summary",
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


# ---------------------------------------------------------------------------- checkpoint.pt
def write_checkpoint(
    path: Path,
    *,
    config: dict[str, Any],
    loss: dict[str, Any],
    optimizers: Sequence[dict[str, Any]],
    buffer: dict[str, Any],
    rng: dict[str, Any],
    progress: Progress,
) -> None:
    """Write ``checkpoint.pt`` (format :data:`CHECKPOINT_VERSION`) atomically: state dicts, RNG states, counters."""
    save_atomically(
        {
            "version": CHECKPOINT_VERSION,
            "config": config,
            "loss": loss,
            "optimizers": list(optimizers),
            "buffer": buffer,
            "rng": rng,
            "progress": asdict(progress),
        },
        path,
    )


def load_checkpoint(path: Path, device: torch.device | str = "cpu") -> dict[str, Any]:
    """Read ``checkpoint.pt``; a damaged one, or one of another format version, is a one-line :class:`ConfigError`.

    It loads with ``weights_only=True`` (:func:`hyperrl.agents.policy.read_checkpoint`): a file that holds anything but
    tensors and plain values is refused before any of its objects is built, so it cannot run code. Only reads:
    the run folder is left as it is, so that a good copy can be put back.
    """
    try:
        return read_checkpoint(path, map_location=device)
    except ValueError as err:
        raise ConfigError(str(err)) from None


# ---------------------------------------------------------------------------- metrics.csv
@dataclass
class NewEpisodes:
    """The episodes one collection finished: ``(return, state_cost, action_cost)`` sums, lengths, and their place."""

    sums: torch.Tensor  # (count, 3)
    lengths: torch.Tensor  # (count,)
    first: int  # episodes of the run before these
    frames_before: int  # frames of the run before this collection
    budget: tuple[int, int] | None = None  # the run's budget before and after, where it counts other than episodes

    @property
    def count(self) -> int:
        return self.sums.shape[0]

    @property
    def spent(self) -> tuple[int, int]:
        """The run's budget (:meth:`~hyperrl.training.protocol.Protocol.spent`) before and after this collection."""
        return self.budget if self.budget is not None else (self.first, self.first + self.count)


def episode_rows(
    episodes: NewEpisodes,
    losses: tuple[float | None, float | None],
    evaluation: dict[str, float],
    progress: Progress,
) -> list[dict[str, Any]]:
    """The ``metrics.csv`` rows of the new episodes; the evaluation goes on the last one."""
    critic_loss, actor_loss = losses
    frames_at_end = (episodes.frames_before + torch.cumsum(episodes.lengths, 0)).tolist()
    rows = []
    for i, ((ret, state_cost, action_cost), length) in enumerate(
        zip(episodes.sums.tolist(), episodes.lengths.tolist(), strict=True)
    ):
        rows.append(
            {
                "episode": episodes.first + i + 1,
                "frames": frames_at_end[i],
                "return": ret,
                "state_cost": state_cost,
                "action_cost": action_cost,
                "length": length,
                "critic_loss": critic_loss,
                "actor_loss": actor_loss,
                "updates": progress.updates,
                "seconds": round(progress.seconds, 3),
                **(evaluation if i == episodes.count - 1 else {}),
            }
        )
    return rows


class MetricsCSV:
    """``metrics.csv``, one row per training episode, truncated on resume to what the checkpoint saw."""

    def __init__(self, path: Path, keep_rows: int | None) -> None:
        self.path = path
        lines = None
        if keep_rows is not None and path.exists():
            with open(path, newline="") as fh:
                lines = fh.readlines()[: keep_rows + 1]
        with replacing(path) as tmp, open(tmp, "w", newline="") as fh:  # a failed rewrite keeps the old rows
            if lines is None:
                csv.writer(fh).writerow(METRIC_COLUMNS)
            else:
                fh.writelines(lines)

    def append(self, rows: list[dict[str, Any]]) -> None:
        """Append ``rows`` (missing columns stay empty) and fsync: on disk before the checkpoint that counts them.

        All rows or none: a failing write (no space, a file-size limit) truncates the file back to its size
        before, so it holds no partial row, and raises ``OSError`` naming the file.
        """
        size = self.path.stat().st_size
        try:
            with open(self.path, "a", newline="") as fh:
                writer = csv.DictWriter(fh, METRIC_COLUMNS)
                for row in rows:
                    writer.writerow({k: _fmt(row.get(k)) for k in METRIC_COLUMNS})
                fh.flush()
                os.fsync(fh.fileno())
        except OSError as err:
            os.truncate(self.path, size)  # shrinking a file needs no space
            raise OSError(err.errno, err.strerror, str(self.path)) from None


def _fmt(value: Any) -> Any:
    if value is None:
        return ""
    if isinstance(value, float):
        return f"{value:.6g}" if math.isfinite(value) else str(value)
    return value


# ---------------------------------------------------------------------------- config.yaml, summary.json
def write_config(run_dir: Path, config: dict[str, Any]) -> None:
    """Write the run's resolved config as ``config.yaml``: the file a run re-runs from."""
    write_atomically(run_dir / CONFIG_FILE, OmegaConf.to_yaml(OmegaConf.create(config)).encode(), durable=False)


def write_summary(
    run_dir: Path, *, env: str | None, agent: str, seed: int, progress: Progress, protocol: Protocol, **extra: Any
) -> dict[str, Any]:
    """Write ``summary.json`` atomically (its existence marks the run finished) and return it.

    ``extra`` are a loop's own entries (DAgger's teacher cost), written after the evaluations.
    """
    evaluations = progress.evaluations
    summary = {
        "env": env,
        "agent": agent,
        "seed": seed,
        "episodes": progress.episodes,
        "frames": progress.frames,
        "updates": progress.updates,
        "seconds": round(progress.seconds, 2),
        "random_return": progress.random_return,
        "first_eval_return": evaluations[0]["eval_return_mean"] if evaluations else None,
        "final_eval_return": evaluations[-1]["eval_return_mean"] if evaluations else None,
        "evaluations": evaluations,
        **extra,
        "protocol": asdict(protocol),
        "code": _code_version(),
        "machine": machine_record(),  # whether another machine's rerun owes bit-for-bit equality
    }
    write_atomically(run_dir / SUMMARY_FILE, json.dumps(summary, indent=2).encode(), durable=False)
    return summary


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


# ---------------------------------------------------------------------------- is it the same run?
_COMPARED_TOP = (("seed", None), ("precision", "fp32"), ("params_source", "true"), ("init_actor", None))
_COMPARED_SECTIONS = ("env", "agent", "protocol")


def config_differences(previous: dict[str, Any], current: dict[str, Any]) -> list[str]:
    """The keys that make ``current`` another run than ``previous``, each as ``key: OLD in the run, NEW now``.

    Seed, precision, what the policy sees of mu, the policy it starts from (``init_actor``), and the env, agent and
    protocol sections. A key that only one side has is a key added to (or dropped from) the configs since the run
    was made; it takes its default there, so only the keys both sides hold are compared (and the sections'
    ``name``).

    Example:
        >>> run = {"seed": 0, "env": {"name": "gyre"}, "agent": {"name": "td3", "actor_lr": 1e-4}}
        >>> config_differences(run, run | {"agent": {"name": "td3", "actor_lr": 0.5}})
        ['agent.actor_lr: 0.0001 in the run, 0.5 now']
    """
    differences = []
    for key, default in _COMPARED_TOP:
        old, new = previous.get(key, default), current.get(key, default)
        same = str(old) == str(new) if key == "params_source" else old == new  # a source is text or its parse
        if not same:
            differences.append(f"{key}: {old} in the run, {new} now")
    for section in _COMPARED_SECTIONS:
        old, new = previous.get(section) or {}, current.get(section) or {}
        keys = sorted(old.keys() & new.keys() | {"name"}, key=lambda k: (k != "name", k))
        differences += [
            f"{section}.{k}: {old.get(k)} in the run, {new.get(k)} now" for k in keys if old.get(k) != new.get(k)
        ]
    return differences


def same_run(previous: dict[str, Any], current: dict[str, Any]) -> bool:
    """Whether ``current`` describes the run recorded as ``previous`` (no :func:`config_differences`).

    Example:
        >>> run = {"seed": 0, "env": {"name": "gyre"}, "agent": {"name": "td3", "hidden": [8]}, "protocol": {}}
        >>> same_run(run, run | {"logger": {"progress": False}}), same_run(run, run | {"seed": 1})
        (True, False)
    """
    return not config_differences(previous, current)


def recorded_config(run_dir: Path) -> dict[str, Any] | None:
    """The resolved config of the run in ``run_dir`` (its ``config.yaml``), ``None`` where there is none."""
    path = run_dir / CONFIG_FILE
    if not path.exists():
        return None
    try:
        return OmegaConf.to_container(OmegaConf.load(path), resolve=True)  # type: ignore[return-value]
    except Exception as err:  # a torn or hand-edited file: yaml's and OmegaConf's errors have no common base
        raise ConfigError(f"{path} cannot be read ({type(err).__name__}); overwrite=true removes the run") from None


def run_files(run_dir: Path) -> list[Path]:
    """The files of a run that ``run_dir`` holds (:data:`RUN_FILES`), in removal order."""
    return [run_dir / name for name in RUN_FILES if (run_dir / name).exists()]


def remove_run(run_dir: Path) -> None:
    """Remove the run in ``run_dir`` as a whole (``overwrite=true``): its files and its W&B folder.

    ``summary.json`` goes first, ``config.yaml`` last: a kill in between leaves an unfinished run of the old
    configuration, which the same command with ``overwrite=true`` removes again. Other files are left alone.
    """
    for path in run_files(run_dir):
        path.unlink()
    wandb_dir = run_dir / "wandb"
    if wandb_dir.is_dir():
        shutil.rmtree(wandb_dir)


def finished_summary(run_dir: Path) -> dict[str, Any] | None:
    """The summary of a finished run in ``run_dir`` (``None`` if there is none), marked ``skipped``."""
    summary_path = run_dir / SUMMARY_FILE
    if not summary_path.exists():
        return None
    return json.loads(summary_path.read_text()) | {"skipped": True}

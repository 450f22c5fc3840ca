"""Where a training run reports as it goes: Weights & Biases (:class:`WandbRun`), the tqdm bar (:class:`ProgressBar`).

Neither affects what a run computes or writes to its folder (:mod:`hyperrl.training.persistence` does that): both
only show.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Mapping
from pathlib import Path
from typing import Any

from tqdm.auto import tqdm

from hyperrl.common.errors import ConfigError

__all__ = ["WANDB_MODES", "ProgressBar", "WandbRun", "check_wandb_mode"]

WANDB_MODES = ("offline", "online", "disabled")


def check_wandb_mode(cfg: Mapping[str, Any]) -> str:
    """The ``mode`` of the ``logger.wandb`` section ``cfg`` (offline by default); others are a :class:`ConfigError`.

    Example:
        >>> check_wandb_mode({}), check_wandb_mode({"mode": "disabled"})
        ('offline', 'disabled')
    """
    mode = cfg.get("mode", "offline")
    if mode not in WANDB_MODES:
        raise ConfigError(f"logger.wandb.mode must be offline, online or disabled, got {mode!r}")
    return mode


class WandbRun:
    """Weights & Biases through TorchRL's ``WandbLogger``; offline by default, so no network is needed."""

    def __init__(self, cfg: Mapping[str, Any], run_dir: Path, config: dict, run_id: str | None) -> None:
        self.logger = None
        self.id = run_id
        mode = check_wandb_mode(cfg)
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
        """Log every numeric column of ``rows`` (``metrics.csv`` rows) at its row's episode."""
        if self.logger is None:
            return
        for row in rows:
            for key, value in row.items():
                if key != "episode" and isinstance(value, int | float):
                    self.logger.log_scalar(key, float(value), step=int(row["episode"]))

    def close(self) -> None:
        """Finish the W&B run (a no-op when disabled)."""
        if self.logger is not None:
            self.logger.experiment.finish()


class ProgressBar:
    """The tqdm bar of a run: episodes done out of the protocol's total, with the last evaluation and frames/s.

    Example:
        >>> bar = ProgressBar(total=4, initial=0, desc="gyre_param/td3", enabled=False)
        >>> bar.advance(3, last_eval=-120.0, frames=30, seconds=0.1, updates=10)
        >>> bar.advance(3, last_eval=-110.0, frames=30, seconds=0.1, updates=20)  # never past the total
        >>> bar.episodes
        4
        >>> bar.close()
    """

    def __init__(self, total: int, initial: int, desc: str, enabled: bool) -> None:
        self.total = total
        self.episodes = min(initial, total)
        self._bar = tqdm(
            total=total, initial=self.episodes, desc=desc, unit="ep", disable=not enabled, dynamic_ncols=True
        )

    def advance(self, episodes: int, *, last_eval: float, frames: int, seconds: float, updates: int) -> None:
        """Count ``episodes`` more (up to the total) and show the last evaluation, ``frames / seconds`` and updates."""
        step = min(episodes, self.total - self.episodes)
        self._bar.update(step)
        self.episodes += step
        self._bar.set_postfix(eval=f"{last_eval:.1f}", fps=f"{frames / (seconds + 1e-9):.0f}", updates=updates)

    def close(self) -> None:
        """Close the bar."""
        self._bar.close()

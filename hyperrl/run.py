"""A checked training run: its resolved config and what follows from it (shared by both training loops).

:func:`hyperrl.trainer.prepare_run` makes one after every check; the replay-buffer loop (:mod:`hyperrl.trainer`)
and the loop through the physics (:mod:`hyperrl.shac_training`) both take it.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch

from hyperrl.evaluation import eval_seed
from hyperrl.persistence import CHECKPOINT
from hyperrl.protocol import Protocol

__all__ = ["Run"]


@dataclass
class Run:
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
        return self.run_dir / CHECKPOINT

    @property
    def reset_at_each_iter(self) -> bool:
        return self.config["collector"]["reset_at_each_iter"]

"""Hydra configs for in-process training tests: the smoke protocol, offline-free, on the CPU."""

from __future__ import annotations

from pathlib import Path

from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

import hyperrl.training.config_schema  # noqa: F401  (registers the schemas that conf/config.yaml names)

ROOT = Path(__file__).resolve().parents[1]


def make_cfg(*overrides: str) -> DictConfig:
    base = ["protocol=smoke", "logger.wandb.mode=disabled", "logger.progress=false", "device=cpu"]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=[*base, *overrides])

"""Hydra configs for in-process training tests: the smoke protocol, offline-free, on the CPU."""

from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torchrl
from hydra import compose, initialize_config_dir
from omegaconf import DictConfig

import hyperrl.training.config_schema  # noqa: F401  (registers the schemas that conf/config.yaml names)
from hyperrl.common.machine import cpu_vendor

ROOT = Path(__file__).resolve().parents[1]


def make_cfg(*overrides: str) -> DictConfig:
    base = ["protocol=smoke", "logger.wandb.mode=disabled", "logger.progress=false", "device=cpu"]
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        return compose("config", overrides=[*base, *overrides])


def reference_platform() -> dict[str, str]:
    """What a recorded bit-for-bit reference must share with this machine: torch, torchrl, torch's kernel choice
    and the CPU's vendor (an AMD and an Intel CPU with AVX-512 both report ``AVX512`` and differ in float32's last
    bits)."""
    return {
        "torch": torch.__version__,
        "torchrl": torchrl.__version__,
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "cpu_vendor": cpu_vendor(),
    }


def skip_unless_recorded_here(recorded: dict[str, str]) -> None:
    """Skip the calling test unless ``recorded`` (a reference's ``platform``) is :func:`reference_platform`."""
    if reference_platform() != recorded:
        pytest.skip(f"reference recorded on {recorded}, this is {reference_platform()}")

"""Build an env from its configuration mapping (``conf/env/*.yaml``): ``system`` picks the class."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from hyperrl.envs.base import ParametricEnv
from hyperrl.envs.gyre import GyreEnv
from hyperrl.envs.ks import KSEnv

__all__ = ["SYSTEMS", "make_env"]

SYSTEMS: dict[str, type[ParametricEnv]] = {"ks": KSEnv, "gyre": GyreEnv}


def make_env(
    env_cfg: Mapping[str, Any],
    *,
    batch_size: int,
    seed: int,
    device: torch.device | str = "cpu",
    max_steps: int | None = None,
) -> ParametricEnv:
    """Instantiate ``env_cfg``: ``system`` picks the class, every other key but ``name`` is a kwarg.

    Example:
        >>> env = make_env({"name": "gyre", "system": "gyre", "A_range": [0.1, 0.1]}, batch_size=4, seed=0)
        >>> env.batch_size
        torch.Size([4])
    """
    kwargs = {k: v for k, v in dict(env_cfg).items() if k not in ("name", "system")}
    kwargs = {k: tuple(v) if isinstance(v, list | tuple) else v for k, v in kwargs.items()}
    system = env_cfg.get("system")
    if system not in SYSTEMS:
        raise ValueError(f"unknown env system {system!r}; choose one of {sorted(SYSTEMS)}")
    if max_steps is not None:
        kwargs["max_steps"] = int(max_steps)
    try:
        return SYSTEMS[system](batch_size=[batch_size], seed=seed, device=device, **kwargs)
    except TypeError as err:  # an unknown keyword
        raise ValueError(f"env {env_cfg.get('name', system)}: {err}") from None

"""What the estimation layer needs to know of an env: its physical parameters, their ranges, their centre."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch

from hyperrl.envs import ParametricEnv, make_env

__all__ = [
    "physical_index",
    "training_ranges",
    "nominal_params",
    "widened_config",
    "reference_env",
    "DEFAULT_MARGIN",
]

# How far beyond the training range the estimators search and the learned one is trained: 25 % of the
# range's width on each side, so that a plant somewhat outside the training range can still be identified.
DEFAULT_MARGIN = 0.25


def reference_env(env_cfg: Mapping[str, Any]) -> ParametricEnv:
    """An unreset one-row env of ``env_cfg``: the constants of its system (ranges, time step, sensors)."""
    return make_env(env_cfg, batch_size=1, seed=0)


def physical_index(env: ParametricEnv) -> torch.Tensor:
    """Positions of ``env.physical_params`` in ``env.param_names`` (a long tensor).

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> physical_index(GyreEnv()).tolist()
        [2, 3]
    """
    names = list(env.param_names)
    if not env.physical_params:
        raise ValueError(f"{type(env).__name__} declares no physical_params: there is nothing to estimate")
    return torch.tensor([names.index(name) for name in env.physical_params], dtype=torch.long)


def training_ranges(env: ParametricEnv) -> torch.Tensor:
    """``(n_physical, 2)`` float64: the training range ``(low, high)`` of each physical parameter.

    Each system keeps the range of parameter ``name`` as its attribute ``<name>_range``.

    Example:
        >>> from hyperrl.envs import KSEnv
        >>> training_ranges(KSEnv(nu_range=(-0.25, 0.25))).tolist()
        [[-0.25, 0.25]]
    """
    return torch.tensor([list(getattr(env, f"{name}_range")) for name in env.physical_params], dtype=torch.float64)


def nominal_params(env: ParametricEnv) -> torch.Tensor:
    """``(n_physical,)`` float64: the centre of each physical parameter's training range."""
    return training_ranges(env).mean(-1)


def widened_config(env_cfg: Mapping[str, Any], margin: float) -> dict[str, Any]:
    """``env_cfg`` with every physical parameter's range widened by ``margin`` of its width on each side.

    A range that lies in ``[0, inf)`` stays there (an amplitude or a frequency does not change sign; the gyre
    refuses negative ones).

    Example:
        >>> widened_config({"name": "ks_param", "system": "ks", "nu_range": [-0.25, 0.25]}, 0.25)["nu_range"]
        [-0.375, 0.375]
        >>> widened_config({"name": "g", "system": "gyre", "omega_range": [0.6, 3.1]}, 0.25)["omega_range"]
        [0.0, 3.725]
    """
    if not margin >= 0:
        raise ValueError(f"the margin must be >= 0, got {margin}")
    env = reference_env(env_cfg)
    cfg = dict(env_cfg)
    for name, (low, high) in zip(env.physical_params, training_ranges(env).tolist(), strict=True):
        width = high - low
        widened_low = low - margin * width
        cfg[f"{name}_range"] = [max(widened_low, 0.0) if low >= 0 else widened_low, high + margin * width]
    return cfg

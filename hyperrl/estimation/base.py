"""The one interface of the estimators: ``estimate(td) -> Tensor [B, params_dim]`` from a window of a rollout."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDict, TensorDictBase

from hyperrl.estimation.common import physical_index, reference_env, training_ranges

__all__ = ["Estimator", "window_tensordict"]


class Estimator:
    """Base of the estimators of the physical parameters of an env of configuration ``env_cfg``.

    :meth:`estimate` takes a TensorDict of batch ``[B, T]`` holding ``observation``, ``action`` and
    ``params`` for ``T`` consecutive steps of an episode, laid out as a rollout's root keys (the
    observation before each action). The physical entries of ``params`` may be NaN; the task entries
    are copied from ``td["params"][:, 0]`` and the physical ones are the estimate. Subclasses implement
    :meth:`_estimate_physical` and may set ``window`` (the ``T`` they need; ``None``: any ``T >= min_steps``).
    """

    window: int | None = None
    min_steps: int = 1

    def __init__(self, env_cfg: Mapping[str, Any]) -> None:
        self.env_cfg = dict(env_cfg)
        self.env = reference_env(env_cfg)
        self.index = physical_index(self.env)
        self.ranges = training_ranges(self.env)

    def estimate(self, td: TensorDictBase) -> torch.Tensor:
        """``[B, params_dim]``: the task entries of ``td["params"][:, 0]`` and the estimated physical ones."""
        if td.batch_dims != 2:
            raise ValueError(f"{type(self).__name__}.estimate: td must have batch [B, T], got {list(td.batch_size)}")
        steps, name = td.batch_size[1], type(self).__name__
        if self.window is not None and steps != self.window:
            raise ValueError(f"{name}.estimate: this estimator reads windows of {self.window} steps, got {steps}")
        if steps < self.min_steps:
            raise ValueError(f"{name}.estimate: a window needs at least {self.min_steps} steps, got {steps}")
        params = td["params"][:, 0].clone()
        physical = self._estimate_physical(td)
        params[:, self.index.to(params.device)] = physical.to(params.dtype)
        return params

    def _estimate_physical(self, td: TensorDictBase) -> torch.Tensor:
        """``[B, n_physical]`` from the window ``td``."""
        raise NotImplementedError


def window_tensordict(observation: torch.Tensor, action: torch.Tensor, params: torch.Tensor) -> TensorDictBase:
    """The ``[B, T]`` TensorDict :meth:`Estimator.estimate` reads: ``observation`` and ``action`` ``[B, T, ...]``,
    and each window's ``params`` ``[B, params_dim]`` repeated over its ``T`` steps."""
    steps = observation.shape[1]
    fields = {"observation": observation, "action": action, "params": params[:, None].expand(-1, steps, -1)}
    return TensorDict(fields, batch_size=observation.shape[:2])

"""Plain MLP actors and critic of the baselines: TD3 (Fujimoto et al. 2018) and SAC (Haarnoja et al. 2018)."""

from __future__ import annotations

from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor
from torch import nn

from hyperrl.nets.precision import PrecisionMixin

__all__ = ["MLPActor", "MLPGaussianActor", "MLPCritic"]


def _mlp(n_in: int, hidden: Sequence[int], n_out: int) -> nn.Sequential:
    layers: list[nn.Module] = []
    for width in hidden:
        layers += [nn.Linear(n_in, width), nn.ReLU()]
        n_in = width
    layers.append(nn.Linear(n_in, n_out))
    return nn.Sequential(*layers)


class MLPActor(PrecisionMixin, nn.Module):
    """``u = tanh(MLP(concat(inputs)))``; the inputs are whatever keys the agent feeds (obs, params).

    Example:
        >>> import torch
        >>> from hyperrl.nets import MLPActor
        >>> MLPActor(in_dim=7, action_dim=2)(torch.rand(4, 3), torch.rand(4, 4)).shape
        torch.Size([4, 2])
    """

    def __init__(self, in_dim: int, action_dim: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.net = _mlp(in_dim, hidden, action_dim)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return torch.tanh(self._compute(self.net, torch.cat(inputs, dim=-1)))


class MLPGaussianActor(PrecisionMixin, nn.Module):
    """``(loc, scale)`` of SAC's Gaussian policy: ``MLP(concat(inputs))`` of width ``2 x action_dim``, split by
    :class:`~tensordict.nn.NormalParamExtractor` (biased softplus scale).

    Example:
        >>> import torch
        >>> from hyperrl.nets import MLPGaussianActor
        >>> loc, scale = MLPGaussianActor(in_dim=7, action_dim=2)(torch.rand(4, 3), torch.rand(4, 4))
        >>> loc.shape, scale.shape
        (torch.Size([4, 2]), torch.Size([4, 2]))
    """

    def __init__(self, in_dim: int, action_dim: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.net = _mlp(in_dim, hidden, 2 * action_dim)
        self.extract_normal = NormalParamExtractor()

    def forward(self, *inputs: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        return self.extract_normal(self._compute(self.net, torch.cat(inputs, dim=-1)))


class MLPCritic(PrecisionMixin, nn.Module):
    """``Q = MLP(concat(inputs))``, the last input being the action.

    Example:
        >>> import torch
        >>> from hyperrl.nets import MLPCritic
        >>> MLPCritic(in_dim=9)(torch.rand(4, 3), torch.rand(4, 4), torch.rand(4, 2)).shape
        torch.Size([4, 1])
    """

    def __init__(self, in_dim: int, hidden: Sequence[int] = (256, 256)) -> None:
        super().__init__()
        self.net = _mlp(in_dim, hidden, 1)

    def forward(self, *inputs: torch.Tensor) -> torch.Tensor:
        return self._compute(self.net, torch.cat(inputs, dim=-1))

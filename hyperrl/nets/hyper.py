"""Hypernetworks that generate, per sample, the weights of a two-layer main network (paper section 3.2).

The main network follows Littwin & Wolf's gated form used by Sarafian et al. (2021):

    x = ReLU((1 + g1) * (v W1) + b1),     out = act((1 + g2) * (x W2) + b2),

where ``v`` is the main-network input and ``(W1, b1, g1, W2, b2, g2)`` are produced by a hypernetwork
from the context ``z = [observation, params]``. The per-sample products are single batched matmuls
(:func:`torch.bmm`), so the modules are purely functional and run under ``torch.vmap`` inside
:class:`~torchrl.objectives.TD3Loss`.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch
from tensordict.nn import NormalParamExtractor
from torch import nn

from hyperrl.nets.precision import PrecisionMixin

__all__ = [
    "ResBlock",
    "HyperEmbedding",
    "HyperMainNet",
    "HyperActor",
    "HyperGaussianActor",
    "HyperCritic",
    "HyperValue",
]

PAPER_EMBEDDING = (256, 512, 1024)


class ResBlock(nn.Module):
    """``x + Linear(ReLU(Linear(ReLU(x))))``."""

    def __init__(self, width: int) -> None:
        super().__init__()
        self.fc1 = nn.Linear(width, width)
        self.fc2 = nn.Linear(width, width)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return x + self.fc2(torch.relu(self.fc1(torch.relu(x))))


class HyperEmbedding(nn.Sequential):
    """Three stages of ``Linear`` + ``blocks_per_stage`` ResBlocks (Sarafian et al. 2021).

    Weights are initialised ``U(±1 / (2 sqrt(fan_in)))`` (half PyTorch's default bound), biases keep
    PyTorch's default.
    """

    def __init__(self, in_features: int, widths: Sequence[int] = PAPER_EMBEDDING, blocks_per_stage: int = 2) -> None:
        layers: list[nn.Module] = []
        previous = in_features
        for width in widths:
            layers.append(nn.Linear(previous, width))
            layers.extend(ResBlock(width) for _ in range(blocks_per_stage))
            previous = width
        super().__init__(*layers)
        self.out_features = previous
        for module in self.modules():
            if isinstance(module, nn.Linear):
                bound = 1.0 / (2.0 * math.sqrt(module.in_features))
                nn.init.uniform_(module.weight, -bound, bound)


class _LayerHeads(nn.Module):
    """The W (in*out), b (out) and g (out) heads of one main layer."""

    def __init__(self, embedding: int, n_in: int, n_out: int, init_bound: float) -> None:
        super().__init__()
        self.n_in, self.n_out = n_in, n_out
        self.weight = nn.Linear(embedding, n_in * n_out)
        self.bias = nn.Linear(embedding, n_out)
        self.gain = nn.Linear(embedding, n_out)
        for head in (self.weight, self.bias, self.gain):
            nn.init.uniform_(head.weight, -init_bound, init_bound)
            nn.init.zeros_(head.bias)

    def forward(self, e: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        W = self.weight(e).unflatten(-1, (self.n_in, self.n_out))
        return W, self.bias(e), self.gain(e)


class HyperMainNet(PrecisionMixin, nn.Module):
    """A hypernetwork of ``context`` and the gated two-layer main network it parametrises.

    Args:
        context_dim: size of the hypernetwork input ``z``.
        main_in: size of the main-network input ``v``.
        main_out: size of the output.
        hidden: main-network hidden width (paper: 256).
        embedding: hypernetwork stage widths (paper: 256, 512, 1024).
        output_activation: ``"tanh"`` (actor) or ``"linear"`` (critic).
        hidden_init / output_init: head init bounds (Sarafian et al.: 0.05 and 0.008).
    """

    def __init__(
        self,
        context_dim: int,
        main_in: int,
        main_out: int,
        hidden: int = 256,
        embedding: Sequence[int] = PAPER_EMBEDDING,
        blocks_per_stage: int = 2,
        output_activation: str = "linear",
        hidden_init: float = 0.05,
        output_init: float = 0.008,
    ) -> None:
        super().__init__()
        if output_activation not in ("tanh", "linear"):
            raise ValueError(f"HyperMainNet: output_activation must be 'tanh' or 'linear', got {output_activation!r}")
        self.embedding = HyperEmbedding(context_dim, embedding, blocks_per_stage)
        width = self.embedding.out_features
        self.layer1 = _LayerHeads(width, main_in, hidden, hidden_init)
        self.layer2 = _LayerHeads(width, hidden, main_out, output_init)
        self.output_activation = output_activation

    def generate(self, context: torch.Tensor) -> dict[str, torch.Tensor]:
        """The per-sample main-network parameters ``W1, b1, g1, W2, b2, g2`` for a ``(B, context_dim)`` batch."""
        e = self.embedding(context)
        W1, b1, g1 = self.layer1(e)
        W2, b2, g2 = self.layer2(e)
        return {"W1": W1, "b1": b1, "g1": g1, "W2": W2, "b2": b2, "g2": g2}

    def forward(self, context: torch.Tensor, main_input: torch.Tensor) -> torch.Tensor:
        batch = context.shape[:-1]
        out = self._compute(self._main, context.reshape(-1, context.shape[-1]), main_input)
        return out.reshape(*batch, out.shape[-1])

    def _main(self, context: torch.Tensor, main_input: torch.Tensor) -> torch.Tensor:
        v = main_input.reshape(-1, 1, main_input.shape[-1])
        p = self.generate(context)
        x = torch.relu((1 + p["g1"]) * torch.bmm(v, p["W1"]).squeeze(1) + p["b1"])
        out = (1 + p["g2"]) * torch.bmm(x.unsqueeze(1), p["W2"]).squeeze(1) + p["b2"]
        return torch.tanh(out) if self.output_activation == "tanh" else out


class HyperActor(HyperMainNet):
    """Deterministic policy ``u = pi(z)`` whose weights come from a hypernetwork of ``z = [obs, params]``.

    Example:
        >>> import torch
        >>> from hyperrl.nets import HyperActor
        >>> actor = HyperActor(obs_dim=3, params_dim=4, action_dim=2, hidden=32, embedding=(32, 32, 32))
        >>> actor(torch.rand(5, 3), torch.rand(5, 4)).shape
        torch.Size([5, 2])
    """

    def __init__(self, obs_dim: int, params_dim: int, action_dim: int, **kwargs) -> None:
        z = obs_dim + params_dim
        super().__init__(z, z, action_dim, output_activation="tanh", **kwargs)

    def forward(self, *context: torch.Tensor) -> torch.Tensor:
        z = torch.cat(context, dim=-1)  # [observation, params], or the observation alone (an agent without mu)
        return super().forward(z, z)


class HyperGaussianActor(HyperMainNet):
    """Gaussian policy head for SAC: the main net of ``HyperActor`` with a linear output of ``2 x action_dim``.

    :class:`~tensordict.nn.NormalParamExtractor` splits the output into ``loc`` and a positive ``scale``
    (biased softplus: the output heads' small init, U(±0.008), starts every sample at ``scale`` about 1 and
    ``loc`` about 0). A ``TanhNormal`` of ``(loc, scale)`` is the policy; see :func:`hyperrl.nets.tanh_normal_actor`.

    Example:
        >>> import torch
        >>> from hyperrl.nets import HyperGaussianActor
        >>> actor = HyperGaussianActor(obs_dim=3, params_dim=4, action_dim=2, hidden=32, embedding=(32, 32, 32))
        >>> loc, scale = actor(torch.rand(5, 3), torch.rand(5, 4))
        >>> loc.shape, bool((scale > 0).all())
        (torch.Size([5, 2]), True)
    """

    def __init__(self, obs_dim: int, params_dim: int, action_dim: int, **kwargs) -> None:
        z = obs_dim + params_dim
        super().__init__(z, z, 2 * action_dim, output_activation="linear", **kwargs)
        self.extract_normal = NormalParamExtractor()

    def forward(self, *context: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        z = torch.cat(context, dim=-1)
        return self.extract_normal(super().forward(z, z))


class HyperCritic(HyperMainNet):
    """Action value ``Q(z, u)``: main-network input ``[z, u]``, weights from a hypernetwork of ``z``.

    Example:
        >>> import torch
        >>> from hyperrl.nets import HyperCritic
        >>> critic = HyperCritic(obs_dim=3, params_dim=4, action_dim=2, hidden=32, embedding=(32, 32, 32))
        >>> critic(torch.rand(5, 3), torch.rand(5, 4), torch.rand(5, 2)).shape
        torch.Size([5, 1])
    """

    def __init__(self, obs_dim: int, params_dim: int, action_dim: int, **kwargs) -> None:
        z = obs_dim + params_dim
        super().__init__(z, z + action_dim, 1, output_activation="linear", **kwargs)

    def forward(self, *context_and_action: torch.Tensor) -> torch.Tensor:
        *context, action = context_and_action
        z = torch.cat(context, dim=-1)
        return super().forward(z, torch.cat((z, action), dim=-1))


class HyperValue(HyperMainNet):
    """State value ``V(z)``: the main network of ``z``, with weights from a hypernetwork of ``z`` (SHAC's critic).

    Example:
        >>> import torch
        >>> from hyperrl.nets import HyperValue
        >>> value = HyperValue(obs_dim=3, params_dim=4, hidden=32, embedding=(32, 32, 32))
        >>> value(torch.rand(5, 3), torch.rand(5, 4)).shape
        torch.Size([5, 1])
    """

    def __init__(self, obs_dim: int, params_dim: int, **kwargs) -> None:
        z = obs_dim + params_dim
        super().__init__(z, z, 1, output_activation="linear", **kwargs)

    def forward(self, observation: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        z = torch.cat((observation, params), dim=-1)
        return super().forward(z, z)

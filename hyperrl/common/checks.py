"""Input validation shared by the dynamics and everything built on them."""

from __future__ import annotations

import math
from collections.abc import Sequence

import torch

__all__ = ["resolve_device", "check_range", "check_seed", "MAX_SEED"]

# torch.manual_seed takes seeds below 2**64 and numpy (TorchRL's seed chain) none below 0; the trainer adds
# offsets of 10_000 and 20_000 for its evaluation and reference streams, so 2**63 - 1 leaves room for both.
MAX_SEED = 2**63 - 1


def resolve_device(device: torch.device | str | None) -> torch.device:
    """Turn ``None``/``"auto"``/a name into a usable ``torch.device``, failing early if it is not there."""
    if device is None or device == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    device = torch.device(device)
    if device.type == "cuda" and not torch.cuda.is_available():
        raise ValueError(f"device={device} requested but no CUDA GPU is available (use device=cpu or auto)")
    if device.type == "mps" and not torch.backends.mps.is_available():
        raise ValueError(f"device={device} requested but MPS is not available (use device=cpu or auto)")
    return device


def check_range(name: str, value: Sequence[float] | float, owner: str) -> tuple[float, float]:
    """A ``(low, high)`` range with ``low <= high`` (equal ends = a fixed value); a scalar means fixed."""
    if isinstance(value, int | float):
        value = (float(value), float(value))
    try:
        low, high = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{owner}: {name} must be a (low, high) pair, got {value!r}") from None
    if not (math.isfinite(low) and math.isfinite(high)):
        raise ValueError(f"{owner}: {name} must be finite, got ({low}, {high})")
    if low > high:
        raise ValueError(f"{owner}: {name} is reversed: low={low} > high={high}")
    return low, high


def check_seed(seed: object, key: str = "seed") -> int:
    """``seed`` as an ``int`` in ``[0, 2**63 - 1]``; anything else is a one-line ``ValueError`` naming ``key``.

    Example:
        >>> check_seed(7)
        7
        >>> try:
        ...     check_seed(-1)
        ... except ValueError as err:
        ...     print(err)
        seed must be an integer in [0, 2**63 - 1], got -1
    """
    if isinstance(seed, bool) or not isinstance(seed, int) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"{key} must be an integer in [0, 2**63 - 1], got {seed!r}")
    return seed

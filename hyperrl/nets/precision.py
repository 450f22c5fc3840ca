"""Numerical precision of the networks' matmuls: float32, or bfloat16 on the CPU's matrix units (AMX, AVX512-BF16).

Three modes, one name each (the ``precision`` key of ``conf/config.yaml``, recorded in ``actor.pt``):

- ``"fp32"``: everything float32, today's behaviour, bit for bit.
- ``"bf16"``: :func:`torch.autocast` to bfloat16 inside the networks' forward. The linear layers, the
  hypernetworks' heads and the main networks' ``bmm`` run in bfloat16 (autocast's lower-precision op list);
  everything else a network computes (ReLU, gates, ``tanh``) follows its inputs' dtype, and every network
  output is cast back to float32. So the TD targets, the losses, the gradients of the float32 weights, the
  optimiser states and the replay buffer stay float32; the backward matmuls run in bfloat16, as autocast
  records them.
- ``"bf16-matmul"``: float32 tensors throughout, but float32 matmuls may use bfloat16 internally
  (``torch.set_float32_matmul_precision("medium")``: oneDNN's bf16 path on the CPU, TF32/bf16 on CUDA).
  The setting is global in torch, so it is switched on only inside the networks' forward and the
  trainer's update (:func:`precision_scope`) and restored after: the physics (KS's DFT matmuls) stays float32.

Example:
    >>> import torch
    >>> from hyperrl.nets import HyperActor
    >>> from hyperrl.nets.precision import set_precision
    >>> actor = set_precision(HyperActor(3, 4, 2, hidden=32, embedding=(32, 32, 32)), "bf16")
    >>> actor(torch.rand(5, 3), torch.rand(5, 4)).dtype  # computed in bfloat16, returned as float32
    torch.float32
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

import torch
from torch import nn

__all__ = ["PRECISIONS", "check_precision", "precision_scope", "set_precision", "PrecisionMixin"]

PRECISIONS = ("fp32", "bf16", "bf16-matmul")


def check_precision(precision: str) -> str:
    """``precision`` if it names a mode, else a one-line ``ValueError``."""
    if precision not in PRECISIONS:
        raise ValueError(f"precision must be one of {', '.join(PRECISIONS)}, got {precision!r}")
    return precision


@contextlib.contextmanager
def precision_scope(precision: str, device_type: str) -> Iterator[None]:
    """The context in which networks compute under ``precision`` on ``device_type`` (``"cpu"``, ``"cuda"``)."""
    if precision == "fp32":
        yield
    elif precision == "bf16":
        with torch.autocast(device_type, dtype=torch.bfloat16):
            yield
    elif precision == "bf16-matmul":
        previous = torch.get_float32_matmul_precision()
        torch.set_float32_matmul_precision("medium")
        try:
            yield
        finally:
            torch.set_float32_matmul_precision(previous)
    else:
        check_precision(precision)


class PrecisionMixin:
    """For the networks of :mod:`hyperrl.nets`: ``self.precision`` (a plain attribute, not in the state dict)
    chooses the mode of :meth:`_compute`."""

    precision: str = "fp32"

    def _compute(self, fn, *inputs: torch.Tensor) -> torch.Tensor:
        """``fn(*inputs)`` under ``self.precision``, its output as float32."""
        if self.precision == "fp32":
            return fn(*inputs)
        with precision_scope(self.precision, inputs[0].device.type):
            out = fn(*inputs)
        return out.float()


def set_precision(module: nn.Module, precision: str) -> nn.Module:
    """Set ``precision`` on every network of ``module`` (in place); returns ``module``."""
    check_precision(precision)
    for sub in module.modules():
        if isinstance(sub, PrecisionMixin):
            sub.precision = precision
    return module

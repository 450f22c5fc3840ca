"""The machine a result was made on, as far as it decides the last bits of a float32 result.

float32 matrix products sum in an order that depends on the SIMD width of the kernels MKL and oneDNN pick
(AVX2, AVX-512, AMX), and long episodes amplify a last-bit difference into a visible one. A run records
:func:`machine_record` in its ``summary.json``; :func:`same_float_kind` tells whether two records owe each
other bit-for-bit equal results (docs/reproducibility.md).

Example:
    >>> record = machine_record()
    >>> sorted(record) == sorted(MACHINE_KEYS) and same_float_kind(record, record)
    True
"""

from __future__ import annotations

import os
import platform
from functools import cache
from pathlib import Path
from typing import Any

import torch

__all__ = ["FLOAT_FLAGS", "FLOAT_ENV_VARS", "MACHINE_KEYS", "cpu_vendor", "machine_record", "same_float_kind"]

# The CPU flags that change which float kernels run (and so the order of summation), in /proc/cpuinfo's spelling.
FLOAT_FLAGS = ("avx2", "fma", "avx512f", "avx512_bf16", "avx512_fp16", "amx_tile", "amx_bf16", "amx_int8")
# Environment variables that pick other kernels on the same CPU (MKL_ENABLE_INSTRUCTIONS=AVX2 on an Intel CPU).
FLOAT_ENV_VARS = ("MKL_ENABLE_INSTRUCTIONS", "ATEN_CPU_CAPABILITY", "ONEDNN_MAX_CPU_ISA")
MACHINE_KEYS = ("cpu", "cpu_vendor", "cpu_flags", "cpu_capability", "kernel_env", "torch", "torch_threads", "arch")


@cache
def _cpuinfo() -> tuple[str, str, tuple[str, ...]]:
    """The CPU's model name, vendor and float-relevant flags (``unknown`` and ``()`` where /proc/cpuinfo is missing)."""
    try:
        text = Path("/proc/cpuinfo").read_text()
    except OSError:
        return platform.processor() or "unknown", "unknown", ()
    model, vendor, flags = "unknown", "unknown", set()
    for line in text.splitlines():
        key, _, value = line.partition(":")
        key = key.strip()
        if key == "model name" and model == "unknown":
            model = value.strip()
        elif key == "vendor_id" and vendor == "unknown":
            vendor = value.strip()
        elif key == "flags" and not flags:
            flags = set(value.split())
    return model, vendor, tuple(flag for flag in FLOAT_FLAGS if flag in flags)


def cpu_vendor() -> str:
    """/proc/cpuinfo's ``vendor_id`` (``GenuineIntel``, ``AuthenticAMD``; ``unknown`` without it): an AMD and an
    Intel CPU can report the same flags and kernel choice and still differ in float32's last bits."""
    return _cpuinfo()[1]


def machine_record() -> dict[str, Any]:
    """CPU model and vendor, its float-relevant flags, torch's kernel choice and version, threads: plain values."""
    model, vendor, flags = _cpuinfo()
    return {
        "cpu": model,
        "cpu_vendor": vendor,
        "cpu_flags": list(flags),
        "cpu_capability": torch.backends.cpu.get_cpu_capability(),
        "kernel_env": {name: os.environ[name] for name in FLOAT_ENV_VARS if name in os.environ},
        "torch": torch.__version__,
        "torch_threads": torch.get_num_threads(),
        "arch": platform.machine(),
    }


def same_float_kind(a: dict[str, Any] | None, b: dict[str, Any] | None) -> bool:
    """Whether float32 results made on machine ``a`` must equal those of ``b`` bit for bit.

    The same CPU flags, kernel choice, kernel variables, torch version and thread count, and the same CPU vendor
    where both records name one (records made before they did are compared on the rest). A missing record (a run
    made before runs recorded their machine) owes nothing.
    """
    if not a or not b:
        return False
    keys = ("cpu_flags", "cpu_capability", "kernel_env", "torch", "torch_threads", "arch")
    vendors = a.get("cpu_vendor"), b.get("cpu_vendor")
    return all(a.get(key) == b.get(key) for key in keys) and (None in vendors or vendors[0] == vendors[1])

"""Bad input is one error class, :class:`ConfigError`, reported as one line ``error: …`` with exit code 2.

Every layer raises it (or a ``ValueError`` that its command turns into it) before any work starts; every command
line ends in :func:`fail`.
"""

from __future__ import annotations

import sys
from typing import NoReturn

__all__ = ["ConfigError", "fail", "os_error"]


class ConfigError(ValueError):
    """Bad user input (a config key, a command-line argument, a file), reported in one line before any work."""


def fail(message: str) -> NoReturn:
    """Print ``error: message`` on stderr (one line) and exit with code 2."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    sys.exit(2)


def os_error(err: OSError) -> str:
    """``[Errno 28] No space left on device``: the OS error without the file name (the caller names the file)."""
    return f"[Errno {err.errno}] {err.strerror}" if err.errno is not None else str(err)

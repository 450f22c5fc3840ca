"""The conventions every command-line entry point shares: bad input is one line ``error: …``, exit code 2."""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
from pathlib import Path
from typing import NoReturn

__all__ = ["UsageError", "OneLineArgumentParser", "fail", "os_error", "check_output_folder"]


class UsageError(ValueError):
    """Bad input from the command line, reported as one line before any work starts."""


def fail(message: str) -> NoReturn:
    """Print ``error: message`` on stderr (one line) and exit with code 2."""
    print(f"error: {' '.join(str(message).split())}", file=sys.stderr)
    sys.exit(2)


class OneLineArgumentParser(argparse.ArgumentParser):
    """``argparse`` whose errors are one ``error: …`` line (no usage block), exit code 2.

    Example:
        >>> parser = OneLineArgumentParser(prog="demo")
        >>> _ = parser.add_argument("--episodes", type=int, default=1)
        >>> parser.parse_args(["--episodes", "3"]).episodes
        3
    """

    def error(self, message: str) -> NoReturn:
        fail(f"{self.prog}: {message}")


def os_error(err: OSError) -> str:
    """``[Errno 28] No space left on device``: the OS error without the file name (the caller names the file)."""
    return f"[Errno {err.errno}] {err.strerror}" if err.errno is not None else str(err)


def check_output_folder(folder: Path, option: str = "--out") -> None:
    """Raise :class:`UsageError` now, before any work, if ``folder`` cannot be created or written to.

    It probes by creating (and at once removing) an empty folder in the nearest existing ancestor, so it
    leaves nothing behind, and it also catches what permission bits do not show (``/proc``, a read-only mount).

    Example:
        >>> try:
        ...     check_output_folder(Path("/proc/hyperrl-out"))
        ... except UsageError as err:
        ...     print(err)
        --out /proc/hyperrl-out cannot be created: [Errno 2] No such file or directory
    """
    folder = Path(folder)
    named = f"{option} {folder}" if option.startswith("-") else f"{option}={folder}"
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise UsageError(f"{named}: {existing} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".hyperrl-probe-", dir=existing))
    except OSError as err:
        verb = "written to" if existing == folder else "created"
        raise UsageError(f"{named} cannot be {verb}: {os_error(err)}") from None

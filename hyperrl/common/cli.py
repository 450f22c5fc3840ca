"""What every command line shares: a parser whose errors are one line, a probe of ``--out``, and ``--overwrite``."""

from __future__ import annotations

import argparse
import os
import tempfile
from pathlib import Path
from typing import NoReturn

from hyperrl.common.errors import ConfigError, fail, os_error

__all__ = ["OneLineArgumentParser", "add_overwrite_option", "check_output_folder"]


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


def check_output_folder(folder: Path, option: str = "--out") -> None:
    """Raise :class:`ConfigError` now, before any work, if ``folder`` cannot be created or written to.

    It probes by creating (and at once removing) an empty folder in the nearest existing ancestor, so it
    leaves nothing behind, and it also catches what permission bits do not show (``/proc``, a read-only mount).

    Example:
        >>> try:
        ...     check_output_folder(Path("/proc/hyperrl-out"))
        ... except ConfigError as err:
        ...     print(err)
        --out /proc/hyperrl-out cannot be created: [Errno 2] No such file or directory
    """
    folder = Path(folder)
    named = f"{option} {folder}" if option.startswith("-") else f"{option}={folder}"
    existing = folder
    while not existing.exists() and existing != existing.parent:
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(f"{named}: {existing} is a file, not a folder")
    try:
        os.rmdir(tempfile.mkdtemp(prefix=".hyperrl-probe-", dir=existing))
    except OSError as err:
        verb = "written to" if existing == folder else "created"
        raise ConfigError(f"{named} cannot be {verb}: {os_error(err)}") from None


def add_overwrite_option(parser: argparse.ArgumentParser) -> None:
    """``--overwrite``: the one option that lets a command replace what ``--out`` holds of another command or of
    other inputs (:func:`hyperrl.common.outputs.check_outputs`).

    Example:
        >>> parser = OneLineArgumentParser(prog="demo")
        >>> add_overwrite_option(parser)
        >>> parser.parse_args([]).overwrite, parser.parse_args(["--overwrite"]).overwrite
        (False, True)
    """
    parser.add_argument(
        "--overwrite",
        action="store_true",
        help="replace the outputs in --out of another command or of other inputs (only the files they list)",
    )

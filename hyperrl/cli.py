"""The conventions every command-line entry point shares: bad input is one line ``error: …``, exit code 2."""

from __future__ import annotations

import argparse
import sys
from typing import NoReturn

__all__ = ["UsageError", "OneLineArgumentParser", "fail"]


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

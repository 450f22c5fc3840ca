"""One writer per run folder: an exclusive ``fcntl.flock`` on ``<run folder>/train.lock`` while a run trains.

The lock file holds the holder's pid (one line), so that a refused trainer can name it. The file stays in the
folder after the run (removing it would let two later trainers lock two different files); what counts is the
``flock``, which the kernel releases when its process ends, killed or not, so a stale file never blocks a run.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path

__all__ = ["LOCK_FILE", "FolderInUse", "RunFolderLock", "check_unlocked"]

LOCK_FILE = "train.lock"


class FolderInUse(RuntimeError):
    """Another process holds the run folder's lock."""


def _refusal(folder: Path, fd: int) -> FolderInUse:
    holder = os.pread(fd, 64, 0).decode(errors="replace").strip() or "unknown"
    return FolderInUse(
        f"run folder {folder} is in use by another trainer (pid {holder}): two writers would mix their "
        "checkpoints and metrics; wait for it to end, or stop it"
    )


def check_unlocked(folder: Path) -> None:
    """Raise :class:`FolderInUse` if a process holds ``folder``'s lock; creates and writes nothing.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> check_unlocked(folder)  # no lock file: free
        >>> with RunFolderLock(folder):
        ...     try:
        ...         check_unlocked(folder)
        ...     except FolderInUse as err:
        ...         print(str(err).split(":")[0].endswith(f"(pid {os.getpid()})"))
        True
    """
    path = Path(folder) / LOCK_FILE
    if not path.exists():
        return
    fd = os.open(path, os.O_RDONLY)
    try:
        try:
            # A lock taken through another descriptor of this very process conflicts too (flock is per
            # open file description), so a trainer also sees its own run as busy.
            fcntl.flock(fd, fcntl.LOCK_SH | fcntl.LOCK_NB)
        except BlockingIOError:
            raise _refusal(Path(folder), fd) from None
        fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


class RunFolderLock:
    """Hold ``folder``'s lock for the duration of a ``with`` block (the folder must exist).

    Raises :class:`FolderInUse`, naming the folder and the holder's pid, when another process holds it.
    """

    def __init__(self, folder: Path) -> None:
        self.folder = Path(folder)
        self._fd: int | None = None

    def __enter__(self) -> RunFolderLock:
        fd = os.open(self.folder / LOCK_FILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            refusal = _refusal(self.folder, fd)
            os.close(fd)
            raise refusal from None
        try:
            os.ftruncate(fd, 0)
            os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        except OSError as err:  # a full disk: report the lock file, as any other write of the run
            os.close(fd)
            raise OSError(err.errno, err.strerror, str(self.folder / LOCK_FILE)) from None
        self._fd = fd
        return self

    def __exit__(self, *exc: object) -> None:
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

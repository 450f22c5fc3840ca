"""Writes that leave the old file or the new one, never half of one, and no temporary file when they fail.

Every file a run, an evaluation or a report writes goes through :func:`replacing` (a temporary name beside the
file, renamed onto it at the end). A failing write (no space, a file-size limit, no permission) removes the
temporary file and raises the ``OSError`` again with the *target* file as its ``filename``, so that the one-line
message of a command names the file the user knows.
"""

from __future__ import annotations

import csv
import os
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

__all__ = ["replacing", "write_atomically", "save_atomically", "fsync_folder", "write_csv", "save_figure"]


@contextmanager
def replacing(path: Path, keep_suffix: bool = False) -> Iterator[Path]:
    """A temporary path beside ``path`` to write to; renamed onto ``path`` when the block succeeds.

    If the block fails, the temporary file is removed and ``path`` keeps its previous content (or stays
    absent). An ``OSError`` is raised again naming ``path``. The temporary file is ``<name>.tmp``, or with
    ``keep_suffix`` ``<stem>.tmp<suffix>`` (so that ``savefig`` still infers the format).

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> with replacing(folder / "out.txt") as tmp:
        ...     _ = tmp.write_text("done")
        >>> sorted(p.name for p in folder.iterdir()), (folder / "out.txt").read_text()
        (['out.txt'], 'done')
    """
    path = Path(path)
    tmp = path.with_name(f"{path.stem}.tmp{path.suffix}" if keep_suffix else f"{path.name}.tmp")
    try:
        yield tmp
        os.replace(tmp, path)
    except OSError as err:
        tmp.unlink(missing_ok=True)
        raise OSError(err.errno, err.strerror, str(path)) from None
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def fsync_folder(folder: Path) -> None:
    """Make a rename in ``folder`` durable (a crash after it keeps the new name)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_atomically(path: Path, data: bytes, durable: bool = True) -> None:
    """Write ``data`` to ``path`` through :func:`replacing`; ``durable`` fsyncs the file and its folder.

    Example:
        >>> import tempfile
        >>> folder = Path(tempfile.mkdtemp())
        >>> write_atomically(folder / "a.bin", b"xyz")
        >>> (folder / "a.bin").read_bytes()
        b'xyz'
    """
    path = Path(path)
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        fh.write(data)
        fh.flush()
        if durable:
            os.fsync(fh.fileno())
    if durable:
        fsync_folder(path.parent)


def write_csv(path: Path, header: list[str], rows: list[list[Any]]) -> None:
    """``header`` and ``rows`` as a CSV file at ``path``, through :func:`replacing`.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "table.csv"
        >>> write_csv(path, ["a", "b"], [[1, 2]])
        >>> path.read_text().splitlines()
        ['a,b', '1,2']
    """
    with replacing(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(header)
        writer.writerows(rows)


def save_figure(fig: Any, path: Path, dpi: int = 110) -> None:
    """``fig.savefig`` to ``path`` through :func:`replacing` (the format from the suffix), then close ``fig``."""
    import matplotlib.pyplot as plt  # only the callers that draw pay for it

    try:
        with replacing(path, keep_suffix=True) as tmp:
            fig.savefig(tmp, dpi=dpi)
    finally:
        plt.close(fig)


class _WriteRecorder:
    """A file for ``torch.save`` that keeps the ``OSError`` of a failing write.

    ``torch.save`` turns it into a ``RuntimeError`` about stream positions; this one lets the caller report
    what the OS said (``[Errno 28] No space left on device``).
    """

    def __init__(self, fh: Any) -> None:
        self._fh = fh
        self.error: OSError | None = None

    def write(self, data: Any) -> int:
        try:
            return self._fh.write(data)
        except OSError as err:
            self.error = err
            raise

    def __getattr__(self, name: str) -> Any:
        return getattr(self._fh, name)


def save_atomically(obj: Any, path: Path) -> None:
    """``torch.save(obj)`` to ``path`` through :func:`replacing`, fsynced: the old file or the new one.

    A failing write raises the OS's ``OSError`` naming ``path``; no ``path.tmp`` is left.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "checkpoint.pt"
        >>> save_atomically({"step": torch.tensor(3)}, path)
        >>> torch.load(path, weights_only=True)
        {'step': tensor(3)}
    """
    path = Path(path)
    with replacing(path) as tmp, open(tmp, "wb") as fh:
        recorder = _WriteRecorder(fh)
        try:
            torch.save(obj, recorder)
        except RuntimeError:
            if recorder.error is not None:
                raise recorder.error from None
            raise
        fh.flush()
        os.fsync(fh.fileno())
    fsync_folder(path.parent)

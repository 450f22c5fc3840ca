"""Safe files: writes that leave the old file or the new one, never half of one, and reads of plain values only.

Every file a run, an evaluation or a report writes goes through :func:`replacing` (a temporary name beside the
file, renamed onto it at the end). A failing write (no space, a file-size limit, no permission) removes the
temporary file and raises the ``OSError`` again with the *target* file as its ``filename``, so that the one-line
message of a command names the file the user knows.
"""

from __future__ import annotations

import csv
import math
import os
import pickle
from collections.abc import Iterable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import torch

__all__ = [
    "replacing",
    "write_atomically",
    "save_atomically",
    "fsync_folder",
    "write_csv",
    "save_figure",
    "load_plain",
]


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


def write_csv(path: Path, columns: Sequence[str], rows: Iterable[Sequence[Any] | Mapping[str, Any]]) -> None:
    """``rows`` under the header ``columns`` as a CSV file at ``path``, through :func:`replacing`: the one CSV writer.

    A row is a sequence in the columns' order, or a mapping read by column (missing keys and other keys are left
    out). A missing value (``None``, or a float NaN) is an empty cell.

    Example:
        >>> import tempfile
        >>> path = Path(tempfile.mkdtemp()) / "table.csv"
        >>> write_csv(path, ["a", "b"], [[1, 2], {"b": float("nan"), "a": 3, "c": 4}])
        >>> path.read_text().splitlines()
        ['a,b', '1,2', '3,']
    """
    with replacing(path) as tmp, open(tmp, "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(columns)
        for row in rows:
            values = [row.get(column) for column in columns] if isinstance(row, Mapping) else row
            writer.writerow(["" if _missing(value) else value for value in values])


def _missing(value: Any) -> bool:
    return value is None or (isinstance(value, float) and math.isnan(value))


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


def load_plain(path: Path, what: str, map_location: torch.device | str = "cpu") -> Any:
    """``torch.load(path, weights_only=True)``: tensors and plain values only, so the file cannot run code.

    A file that holds anything else (a pickled object, which on loading could run whatever it names) is
    refused with a one-line ``ValueError`` naming the file and ``what`` it should have been, before any of
    its objects is built. A damaged file is a one-line ``ValueError`` too.

    Example:
        >>> import tempfile, torch
        >>> path = Path(tempfile.mkdtemp()) / "actor.pt"
        >>> torch.save({"format": 1, "weights": torch.zeros(2)}, path)
        >>> load_plain(path, "a hyperrl policy file")["weights"]
        tensor([0., 0.])
        >>> torch.save({"format": 1, "obj": Path(".")}, path)
        >>> try:
        ...     load_plain(path, "a hyperrl policy file")
        ... except ValueError as err:
        ...     print(str(err).split(" is ", 1)[1])
        not a hyperrl policy file: it holds objects other than tensors and plain values
    """
    path = Path(path)
    if path.stat().st_size == 0:
        raise ValueError(f"{path} is empty (its write was cut off)")
    try:
        return torch.load(path, map_location=map_location, weights_only=True)
    except pickle.UnpicklingError as err:
        if "global" in str(err).lower():  # the unpickler met a class or function: an object, not plain data
            raise ValueError(f"{path} is not {what}: it holds objects other than tensors and plain values") from None
        raise ValueError(f"{path} is damaged or truncated ({type(err).__name__}: {_first_sentence(err)})") from None
    except Exception as err:  # torch.load fails on damaged files with RuntimeError, EOFError, ...
        raise ValueError(f"{path} is damaged or truncated ({type(err).__name__}: {_first_sentence(err)})") from None


def _first_sentence(err: BaseException) -> str:
    return " ".join(str(err).split()).split(". ")[0][:160]  # torch's first sentence says what failed

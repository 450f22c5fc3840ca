"""What wrote an output folder: no command replaces another command's outputs, or its own of other inputs, unasked.

Every command line that writes a folder of outputs (``--out``) calls :func:`check_outputs` right after parsing
its arguments, before any work, and writes through :func:`~hyperrl.common.outputs.staged_outputs`, which then
records in the folder's manifest, :data:`~hyperrl.common.files.MANIFEST_FILE`, the command, its inputs (the RUN
arguments, relative to the folder, and the arguments that change its outputs) and the files it wrote. The rules:

- a missing or empty folder is free;
- a manifest of the same command and inputs: the command regenerates its own outputs (and removes those of its
  earlier files it no longer writes). A command with subcommands (``python -m hyperrl.estimation``) keeps one
  entry per subcommand: its subcommands share a folder, their files never share a name;
- a manifest of another command, or of the same (sub)command on other inputs: refused, unless ``overwrite``;
  then the files that manifest lists (and only those) are removed once the new outputs are in;
- no manifest, and every file a name this command writes, its main file among them: its outputs from before
  manifests existed (the committed studies of ``docs/results/``), which it regenerates;
- no manifest and other files: refused, unless ``overwrite``; then the command writes beside them, replacing
  only the files of the names it writes.

The files a command looks at are those directly in the folder and in the subfolders its names reach (the
maps' ``maps/``), hidden ones (``.name``) left out: another subfolder is another folder of outputs (a fit's
``estimator_w20/``), which the command never writes into.
"""

from __future__ import annotations

import fnmatch
import json
import os
import shutil
import tempfile
from collections.abc import Iterable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath
from typing import Any

from hyperrl.common.cli import check_output_folder
from hyperrl.common.errors import ConfigError
from hyperrl.common.files import write_atomically

__all__ = [
    "MANIFEST_FILE",
    "OutputClaim",
    "Outputs",
    "check_outputs",
    "claim_folder",
    "input_path",
    "record_outputs",
    "staged_outputs",
]

SHOWN = 3  # files named in a refusal, then "and N more"


@dataclass(frozen=True)
class Outputs:
    """What a command line writes into its ``--out`` folder.

    ``names``: glob patterns of every file it writes, relative to the folder (``maps/*.png``; a ``*`` stays
    inside one folder), those of all its subcommands for a command that has them; ``main``: the patterns of
    which a folder without a manifest must hold one to be this (sub)command's (default: the first name);
    ``part``: the subcommand; ``in_place``: files it writes into the folder directly as it works (a log it
    resumes from), which the manifest lists too.

    Example:
        >>> maps = Outputs("python -m hyperrl.evaluate", ("generalization.csv", "*.png", "maps/*.png"))
        >>> maps.writes("maps/gyre_td3_seed0.png"), maps.writes("sub/x.png"), maps.label
        (True, False, 'python -m hyperrl.evaluate')
    """

    command: str
    names: tuple[str, ...]
    main: tuple[str, ...] = ()
    part: str = ""
    in_place: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return f"{self.command} {self.part}".strip()

    def writes(self, name: str, patterns: Iterable[str] | None = None) -> bool:
        """Whether ``name`` (relative, ``/``-separated) is one of ``patterns`` (default: every name it writes)."""
        parts = name.split("/")
        for pattern in self.names if patterns is None else patterns:
            wanted = pattern.split("/")
            if len(wanted) == len(parts) and all(map(fnmatch.fnmatchcase, parts, wanted)):
                return True
        return False

    def looked_at(self, out: Path) -> list[str]:
        """The files of ``out`` this command looks at (the module's doc), relative and sorted."""
        folders = sorted({str(PurePosixPath(pattern).parent) for pattern in self.names})
        found = []
        for folder in folders:
            where = out if folder == "." else out / folder
            if where.is_dir():
                prefix = "" if folder == "." else f"{folder}/"
                found += [prefix + p.name for p in where.iterdir() if p.is_file() and not p.name.startswith(".")]
        return sorted(found)


@dataclass(frozen=True)
class OutputClaim:
    """The outcome of :func:`check_outputs`: what the manifest will say, and which earlier files go."""

    out: Path
    outputs: Outputs
    inputs: dict[str, Any]
    kept: dict[str, Any] = field(default_factory=dict)  # the entries of the command's other subcommands
    replaces: tuple[str, ...] = ()  # earlier outputs, removed once the new ones are in unless rewritten


def input_path(path: str | Path, out: str | Path) -> str:
    """``path`` as an input of a manifest: relative to the output folder, so that a study moved or cloned elsewhere
    (runs and outputs together) still regenerates its outputs.

    Example:
        >>> input_path("/data/study/runs/td3/seed0", "/data/study/maps")
        '../runs/td3/seed0'
    """
    return os.path.relpath(Path(path).resolve(), Path(out).resolve())


def _plain(inputs: Mapping[str, Any]) -> dict[str, Any]:
    """``inputs`` as the manifest holds them (JSON: tuples are lists, paths strings), so that they compare equal."""
    return json.loads(json.dumps(dict(inputs), default=str, sort_keys=True))


def _listing(names: list[str]) -> str:
    shown = ", ".join(names[:SHOWN])
    return shown + (f" and {len(names) - SHOWN} more" if len(names) > SHOWN else "")


def _differences(then: Mapping[str, Any], now: Mapping[str, Any]) -> str:
    """``cells: 3 there, 5 now; runs differ``: the inputs that differ, short values shown."""
    said = []
    for key in sorted(set(then) | set(now)):
        old, new = then.get(key), now.get(key)
        option = key.replace("_", "-")  # the inputs are named as their options
        if old != new:
            old_text, new_text = json.dumps(old), json.dumps(new)
            if len(old_text) + len(new_text) <= 80:
                said.append(f"{option}: {old_text} there, {new_text} now")
            elif isinstance(old, list) and isinstance(new, list):
                both = len(set(map(str, old)) & set(map(str, new)))
                said.append(f"{option} differ: {len(old)} there, {len(new)} now, {both} in both")
            else:
                said.append(f"{option} differ")
    return "; ".join(said)


def _read_manifest(out: Path) -> dict[str, Any] | None:
    path = out / MANIFEST_FILE
    if not path.is_file():
        return None
    try:
        manifest = json.loads(path.read_text())
        if manifest.get("format") != MANIFEST_FORMAT or not isinstance(manifest.get("parts"), dict):
            raise ValueError("not a manifest of this version")
        return manifest
    except (OSError, ValueError, AttributeError) as err:
        raise ConfigError(
            f"--out {out}: its record of what wrote it, {MANIFEST_FILE}, cannot be read ({err}); give another "
            "--out, or --overwrite to write beside its files (replacing only the files of the names it writes)"
        ) from None


def check_outputs(out: str | Path, outputs: Outputs, inputs: Mapping[str, Any], overwrite: bool = False) -> OutputClaim:
    """Raise :class:`ConfigError` now, before any work, if writing ``outputs`` into ``out`` would replace outputs
    unasked (the rules of the module's doc); else the claim that the folder's next
    :func:`~hyperrl.common.outputs.staged_outputs` records.

    Example:
        >>> import tempfile
        >>> from hyperrl.common.outputs import staged_outputs
        >>> out = Path(tempfile.mkdtemp()) / "maps"
        >>> maps = Outputs("python -m hyperrl.evaluate", ("generalization.csv",))
        >>> _ = check_outputs(out, maps, {"runs": ["../runs/a"]})
        >>> with staged_outputs(out) as scratch:
        ...     _ = (scratch / "generalization.csv").write_text("x")
        >>> _ = check_outputs(out, maps, {"runs": ["../runs/a"]})  # the same inputs: regenerated
        >>> try:
        ...     check_outputs(out, maps, {"runs": ["../runs/b"]})
        ... except ConfigError as err:
        ...     print(str(err).split(": ", 1)[1])
        it holds the outputs of python -m hyperrl.evaluate for other inputs (runs: ["../runs/a"] there, ...
    """
    out = Path(out)
    check_output_folder(out)
    inputs = _plain(inputs)
    refused = f"--out {out}: it holds the outputs of"
    advice = "give another --out, or --overwrite to replace them"
    manifest = _read_manifest(out) if out.is_dir() else None
    kept: dict[str, Any] = {}
    replaces: tuple[str, ...] = ()
    if manifest is None:
        files = outputs.looked_at(out) if out.is_dir() else []
        main = outputs.main or outputs.names[:1]
        earlier = all(map(outputs.writes, files)) and any(outputs.writes(f, main) for f in files)
        if files and not earlier and not overwrite:
            others = [f for f in files if not outputs.writes(f)] or files
            raise ConfigError(
                f"--out {out}: it holds files that are not outputs of {outputs.label} ({_listing(others)}) and no "
                f"record of what wrote them ({MANIFEST_FILE}); give another --out, or --overwrite to write beside "
                "them (replacing only the files of the names it writes)"
            )
    elif manifest.get("command") != outputs.command:
        parts = manifest["parts"]
        if not overwrite:
            held = " and ".join(f"{manifest.get('command')} {part}".strip() for part in sorted(parts))
            files = sorted({f for entry in parts.values() for f in entry.get("files", [])})
            raise ConfigError(f"{refused} {held or manifest.get('command')} ({_listing(files)}); {advice}")
        replaces = tuple(sorted({f for entry in parts.values() for f in entry.get("files", [])}))
    else:
        parts = manifest["parts"]
        entry = parts.get(outputs.part)
        if entry is not None and entry.get("inputs") != inputs and not overwrite:
            why = _differences(entry.get("inputs") or {}, inputs)
            raise ConfigError(f"{refused} {outputs.label} for other inputs ({why}); {advice}")
        kept = {part: other for part, other in parts.items() if part != outputs.part}
        replaces = tuple(entry.get("files", [])) if entry is not None else ()
    claim = OutputClaim(out, outputs, inputs, kept, replaces)
    claim_folder(claim)
    return claim


@contextmanager
def staged_outputs(out: Path, claim: OutputClaim | None = None) -> Iterator[Path]:
    """A scratch folder beside ``out`` to write a command's outputs into; they move into ``out`` when the block ends.

    All or nothing: if the block fails, ``out`` is left as it was and the scratch folder is removed; an ``OSError``
    of a file in the scratch folder is raised again naming the file of ``out`` it was to become (the one the user
    knows). Every command line that writes a folder of outputs (``--out``) writes through it. Once the files are
    in, the folder's manifest records them under ``claim``, by default the folder's last
    :func:`check_outputs` (and the earlier outputs it replaces go); without either, no
    manifest is written.

    Example:
        >>> import tempfile
        >>> out = Path(tempfile.mkdtemp()) / "maps"
        >>> with staged_outputs(out) as scratch:
        ...     _ = (scratch / "a.csv").write_text("x")
        >>> sorted(p.name for p in out.iterdir()), sorted(p.name for p in out.parent.iterdir())
        (['a.csv'], ['maps'])
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    scratch = Path(tempfile.mkdtemp(prefix=f".{out.name}-", dir=out.parent))
    try:
        yield scratch
        record_outputs(out, _move_into(scratch, out), claim)
    except OSError as err:
        if err.filename is None or not Path(err.filename).is_relative_to(scratch):
            raise
        raise OSError(err.errno, err.strerror, str(out / Path(err.filename).relative_to(scratch))) from None
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


def _move_into(source: Path, target: Path, prefix: str = "") -> list[str]:
    """Move the files of ``source`` into ``target``; their paths relative to ``target``."""
    target.mkdir(parents=True, exist_ok=True)
    moved = []
    for item in sorted(source.iterdir()):
        if item.is_dir():
            moved += _move_into(item, target / item.name, f"{prefix}{item.name}/")
        else:
            os.replace(item, target / item.name)
            moved.append(prefix + item.name)
    return moved


# ---------------------------------------------------------------------------- the manifest of an output folder
#: The manifest of an output folder . Hidden, so that a folder's listing, its globs
#: (``*.csv``) and the files a study commits show the command's outputs alone; every refusal names it.
MANIFEST_FILE = ".hyperrl-outputs.json"
MANIFEST_FORMAT = 1
# The claims checked and not yet recorded, by folder: staged_outputs(out) records the one of its folder, so that a
# writer that knows nothing of manifests (control's write_outputs) still leaves one.
_CLAIMS: dict[str, OutputClaim] = {}


def _remove(out: Path, name: str) -> None:
    """Remove the earlier output ``name`` of ``out``, and the folders it leaves empty; nothing outside ``out``."""
    relative = PurePosixPath(name)
    if relative.is_absolute() or ".." in relative.parts:  # a manifest edited by hand names only its own folder
        return
    path = out.joinpath(*relative.parts)
    if path.is_file() or path.is_symlink():
        path.unlink()
    parent = path.parent
    while parent != out and parent.is_dir() and not any(parent.iterdir()):
        parent.rmdir()
        parent = parent.parent


def claim_folder(claim: OutputClaim) -> None:
    """Keep ``claim`` (:func:`check_outputs`'s) for its folder's next :func:`record_outputs`."""
    _CLAIMS[str(Path(claim.out).resolve())] = claim


def record_outputs(out: str | Path, written: Iterable[str] = (), claim: OutputClaim | None = None) -> None:
    """Record ``written`` (relative paths) in ``out``'s manifest, :data:`MANIFEST_FILE`, under ``claim`` (default:
    the folder's last :func:`check_outputs`), after removing the earlier outputs it
    replaces; nothing without a claim.

    :func:`staged_outputs` calls it once the new files are in; a command that writes into ``out`` directly
    (appending rows) calls it itself.
    """
    out = Path(out)
    registered = _CLAIMS.pop(str(out.resolve()), None)
    claim = claim or registered
    if claim is None:
        return
    names = set(written) | {name for name in claim.outputs.in_place if (out / name).is_file()}
    for name in sorted(set(claim.replaces) - names):
        _remove(out, name)
    parts = {**claim.kept, claim.outputs.part: {"inputs": claim.inputs, "files": sorted(names)}}
    manifest = {"format": MANIFEST_FORMAT, "command": claim.outputs.command, "parts": parts}
    out.mkdir(parents=True, exist_ok=True)
    write_atomically(out / MANIFEST_FILE, (json.dumps(manifest, indent=2, sort_keys=True) + "\n").encode())

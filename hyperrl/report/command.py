"""Turn run folders into the paper's tables (1–4) with interval estimates, and the learning-curve figures.

The command line of the report, ``python -m hyperrl.report ROOT... --out FOLDER``; bad input ends in one
``error: ...`` line and exit code 2 before any work (:mod:`hyperrl.cli`).
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
import tempfile
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml
from omegaconf.errors import OmegaConfBaseException

from hyperrl.cli import OneLineArgumentParser, fail
from hyperrl.report.figures import plot_curves
from hyperrl.report.markdown import format_comparisons, format_markdown
from hyperrl.report.runs import load_runs, select_runs
from hyperrl.report.statistics import DEFAULT_REPS, DEFAULT_SEED
from hyperrl.report.tables import COMPARISON_COLUMNS, comparison_table, results_table, write_csv

__all__ = ["main"]


def _int_at_least(low: int) -> Callable[[str], int]:
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
        if value < low:
            raise argparse.ArgumentTypeError(f"must be >= {low}, got {value}")
        return value

    parse.__name__ = f"integer >= {low}"
    return parse


def _check_out(out: Path) -> None:
    """Fail before any work if ``out`` cannot become the output folder."""
    if out.exists() and not out.is_dir():
        fail(f"report: --out {out} is a file, not a folder")
    existing = next(p for p in (out, *out.parents) if p.exists())
    if not existing.is_dir():
        fail(f"report: --out {out}: {existing} is a file, not a folder")
    try:  # a real probe: permissions alone do not tell (read-only mounts, /proc)
        os.rmdir(tempfile.mkdtemp(prefix=".report-probe-", dir=existing))
    except OSError as err:
        fail(f"report: --out {out}: cannot write in {existing} ({err.strerror})")


def main(argv: Sequence[str] | None = None) -> int:
    """The report's command line: read the run folders under the roots, write the tables and figures to ``--out``.

    Returns the exit code (0); bad input exits with code 2 and one ``error: ...`` line before any work.
    Everything is written to a scratch folder first and moved into ``--out`` at the end, so an interrupted
    report never leaves half of its files.
    """
    parser = OneLineArgumentParser(prog="python -m hyperrl.report", description=__doc__.splitlines()[0])
    parser.add_argument("roots", nargs="+", help="folders to search for run folders (runs/, multirun/)")
    parser.add_argument("--out", default="report", help="output folder for results.md, results.csv and figures")
    parser.add_argument(
        "--smooth", type=_int_at_least(1), default=20, help="moving-average window of the training curves"
    )
    parser.add_argument(
        "--include-unfinished", action="store_true", help="also report runs without summary.json (left out by default)"
    )
    parser.add_argument(
        "--reps", type=_int_at_least(1), default=DEFAULT_REPS, help="bootstrap resamples of the intervals"
    )
    parser.add_argument("--seed", type=_int_at_least(0), default=DEFAULT_SEED, help="seed of the bootstrap")
    args = parser.parse_args(argv)
    for root in args.roots:
        if not Path(root).is_dir():
            fail(f"report: {root} is not a folder" if Path(root).exists() else f"report: no such folder {root}")
    _check_out(Path(args.out))
    try:
        all_runs = load_runs(args.roots)
    except (OSError, ValueError, KeyError, AttributeError, OmegaConfBaseException, yaml.YAMLError) as err:
        fail(f"report: cannot read the run folders under {' '.join(args.roots)} ({type(err).__name__}: {err})")
    if not all_runs:
        fail(f"report: no run folders (with metrics.csv and config.yaml) under {' '.join(args.roots)}")
    runs, notes = select_runs(all_runs, include_unfinished=args.include_unfinished)
    if not runs:
        fail(
            f"report: no finished runs (with summary.json) under {' '.join(args.roots)}: "
            f"{len(all_runs)} unfinished; --include-unfinished reports them"
        )
    table = results_table(runs, reps=args.reps, seed=args.seed)
    comparisons = comparison_table(runs, table, reps=args.reps, seed=args.seed)
    markdown = format_markdown(table, notes, reps=args.reps, seed=args.seed)
    if comparisons:
        markdown += "\n\n" + format_comparisons(comparisons)
    out = Path(args.out)
    try:
        written = _write_report(out, runs, table, comparisons, markdown, args.smooth)
    except OSError as err:  # no space, a file-size limit, no permission: one line, and no half of the files
        fail(f"report: cannot write {err.filename or out}: [Errno {err.errno}] {err.strerror}")
    sys.stdout.write(markdown + "\n")
    left_out = len(all_runs) - len(runs)
    sys.stdout.write(f"{len(runs)} runs ({left_out} left out) -> {', '.join(str(p) for p in written)}\n")
    return 0


def _write_report(out: Path, runs, table, comparisons, markdown: str, smooth: int) -> list[Path]:
    out.parent.mkdir(parents=True, exist_ok=True)
    # Everything goes to a scratch folder first, so an interrupted report never leaves half of its files.
    scratch = Path(tempfile.mkdtemp(prefix=".report-", dir=out.parent))
    try:
        (scratch / "results.md").write_text(markdown + "\n")
        write_csv(table, scratch / "results.csv")
        if comparisons:
            write_csv(comparisons, scratch / "comparisons.csv", COMPARISON_COLUMNS)
        plot_curves(runs, scratch, smooth=smooth)
        out.mkdir(exist_ok=True)
        written = []
        for path in sorted(scratch.iterdir()):
            os.replace(path, out / path.name)
            written.append(out / path.name)
    finally:
        shutil.rmtree(scratch, ignore_errors=True)
    return written

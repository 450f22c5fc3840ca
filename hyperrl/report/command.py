"""Turn run folders into the paper's tables (1–4) with interval estimates, and the learning-curve figures.

The command line of the report, ``python -m hyperrl.report ROOT... --out FOLDER``; bad input ends in one
``error: ...`` line and exit code 2 before any work (:mod:`hyperrl.common.cli`): so do a missing ``rliable``
(the ``report`` extra, ``pip install -e '.[report]'``) and a FOLDER that holds outputs of another command or of
other inputs, unless ``--overwrite`` (:mod:`hyperrl.common.outputs`).
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

import yaml
from omegaconf.errors import OmegaConfBaseException

from hyperrl.common.cli import OneLineArgumentParser, add_overwrite_option
from hyperrl.common.errors import ConfigError, fail
from hyperrl.common.files import write_csv
from hyperrl.common.outputs import Outputs, check_outputs, input_path, staged_outputs
from hyperrl.report.figures import plot_curves
from hyperrl.report.markdown import format_comparisons, format_markdown
from hyperrl.report.runs import load_runs, select_runs
from hyperrl.report.statistics import DEFAULT_REPS, DEFAULT_SEED
from hyperrl.report.tables import COLUMNS, COMPARISON_COLUMNS, EXTRA_COLUMNS, comparison_table, results_table

__all__ = ["main"]

OUTPUTS = Outputs("python -m hyperrl.report", ("results.md", "results.csv", "comparisons.csv", "curves_*.png"))
INSTALL_REPORT = "the report needs rliable: pip install -e '.[report]'"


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


def _check_rliable() -> None:
    """Fail before any work without rliable (and what it imports: arch, pandas), which the intervals need."""
    try:
        import rliable.library  # noqa: F401  (the import the statistics make, lazily, in the middle of the work)
        import rliable.metrics  # noqa: F401
    except ImportError:
        fail(INSTALL_REPORT)


def _check_out(args) -> None:
    """Fail before any work if ``--out`` cannot become the output folder, or holds outputs it must not replace."""
    out = Path(args.out)
    inputs = {
        "roots": [input_path(root, out) for root in args.roots],
        **{key: getattr(args, key) for key in ("smooth", "include_unfinished", "reps", "seed")},
    }
    try:
        check_outputs(out, OUTPUTS, inputs, args.overwrite)
    except ConfigError as err:
        fail(f"report: {err}")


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
    add_overwrite_option(parser)
    args = parser.parse_args(argv)
    _check_rliable()
    for root in args.roots:
        if not Path(root).is_dir():
            fail(f"report: {root} is not a folder" if Path(root).exists() else f"report: no such folder {root}")
    _check_out(args)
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
    """Every file of the report, or none (:func:`~hyperrl.common.outputs.staged_outputs`); the paths written."""
    with staged_outputs(out) as scratch:
        (scratch / "results.md").write_text(markdown + "\n")
        write_csv(scratch / "results.csv", COLUMNS + EXTRA_COLUMNS, table)
        if comparisons:
            write_csv(scratch / "comparisons.csv", COMPARISON_COLUMNS, comparisons)
        plot_curves(runs, scratch, smooth=smooth)
        names = sorted(path.name for path in scratch.iterdir())
    return [out / name for name in names]

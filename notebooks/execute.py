"""Re-execute the notebooks through a Jupyter kernel and store their outputs: ``python notebooks/execute.py``.

The committed notebooks carry their outputs (figures, tables) so that a reader sees them on a code host and in the
docs without running anything; this is the one command that makes those outputs, from the committed runs.
``python notebooks/execute.py results.ipynb --out /tmp/x`` executes one notebook into another folder instead.
PNG outputs are stored as 256-colour palette PNGs (:func:`compact_png`).
Needs ``pip install torch==2.13.0 -e '.[notebooks]'`` (nbclient, ipykernel, nbformat).
"""

from __future__ import annotations

import argparse
import base64
import io
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import nbformat
from nbclient import NotebookClient
from PIL import Image

HERE = Path(__file__).resolve().parent
NOTEBOOKS = sorted(HERE.glob("*.ipynb"))
# Per cell: the fallback of results.ipynb trains four smoke runs in one cell when there are no committed runs.
CELL_TIMEOUT_S = 3600


def compact_png(data: str) -> str:
    """A base64 PNG re-encoded with a 256-colour palette, or unchanged where that is not smaller.

    The figures are colour maps (256 colours each) and lines on white, so the palette looks the same and stores
    3-4 times smaller: what keeps each committed notebook well under 2 MB.
    """
    picture = Image.open(io.BytesIO(base64.b64decode(data)))
    if picture.mode in ("RGBA", "LA", "P"):
        picture = picture.convert("RGBA")
        white = Image.new("RGBA", picture.size, "white")
        picture = Image.alpha_composite(white, picture)
    buffer = io.BytesIO()
    picture.convert("RGB").quantize(256, method=Image.Quantize.FASTOCTREE).save(buffer, format="PNG", optimize=True)
    smaller = base64.b64encode(buffer.getvalue()).decode("ascii")
    return smaller if len(smaller) < len(data) else data


def execute(path: Path, out: Path | None = None, cwd: Path | None = None) -> nbformat.NotebookNode:
    """Run every cell of ``path`` in a fresh ``python3`` kernel and write the notebook with its outputs to ``out``.

    ``out`` defaults to ``path`` itself (in place). ``cwd`` is the kernel's working folder (default: the notebook's
    folder, as Jupyter does). A cell that raises stops the run with :class:`nbclient.exceptions.CellExecutionError`,
    and nothing is written.
    """
    notebook = nbformat.read(path, as_version=4)
    client = NotebookClient(
        notebook,
        timeout=CELL_TIMEOUT_S,
        kernel_name="python3",
        # No per-cell timestamps: they would make every re-execution a diff of every cell.
        record_timing=False,
        resources={"metadata": {"path": str(cwd or path.parent)}},
        # The kernel's log warns that it talks over (loopback) TCP unencrypted, on every start; errors still show.
        extra_arguments=["--IPKernelApp.log_level=ERROR"],
    )
    client.execute()
    for cell in notebook.cells:
        for output in cell.get("outputs", []):
            if "image/png" in output.get("data", {}):
                output["data"]["image/png"] = compact_png(output["data"]["image/png"])
    nbformat.validate(notebook)
    target = out or path
    target.parent.mkdir(parents=True, exist_ok=True)
    nbformat.write(notebook, target)
    return notebook


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python notebooks/execute.py", description=__doc__.splitlines()[0])
    parser.add_argument("notebooks", nargs="*", help="notebook files or names in notebooks/ (default: all of them)")
    parser.add_argument("--out", type=Path, help="write the executed notebooks here instead of in place")
    args = parser.parse_args(argv)
    paths = [Path(n) if Path(n).is_file() else HERE / n for n in args.notebooks] or NOTEBOOKS
    for path in paths:
        if not path.is_file():
            parser.error(f"no such notebook: {path}")
    for path in paths:
        start = time.perf_counter()
        target = args.out / path.name if args.out else path
        execute(path.resolve(), target)
        size = target.stat().st_size / 1e6
        print(f"{path.name}: executed in {time.perf_counter() - start:.0f} s -> {target} ({size:.2f} MB)")
    return 0


if __name__ == "__main__":
    sys.exit(main())

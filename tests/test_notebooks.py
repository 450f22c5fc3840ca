"""The notebooks: committed executed (their outputs are what a reader sees), and run through a real Jupyter kernel.

The kernel runs go through ``notebooks/execute.py``, the documented command, into ``tmp_path``: the committed
notebooks are never executed in place, and their stored outputs are never compared with a new run's (figures and
timings differ across machines); what is checked is that every cell runs, and what the outputs must hold.
"""

from __future__ import annotations

import importlib.util
import json
from pathlib import Path
from types import ModuleType
from typing import Any

import pytest

ROOT = Path(__file__).resolve().parents[1]
NOTEBOOKS = sorted((ROOT / "notebooks").glob("*.ipynb"))
IDS = [path.stem for path in NOTEBOOKS]
COMMAND = "python notebooks/execute.py"
# What a code host renders and a clone downloads: figures at modest resolution, not megabytes each.
MAX_BYTES = 2_000_000


def executor() -> ModuleType:
    """``notebooks/execute.py``: a script beside the notebooks, not a module of the package."""
    for module in ("nbclient", "ipykernel", "nbformat"):
        pytest.importorskip(module, reason=f"{module} is not installed: pip install -e '.[test]' runs the notebooks")
    spec = importlib.util.spec_from_file_location("notebooks_execute", ROOT / "notebooks" / "execute.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def outputs(notebook: dict[str, Any]) -> list[dict[str, Any]]:
    return [output for cell in notebook["cells"] if cell["cell_type"] == "code" for output in cell["outputs"]]


def stream_text(notebook: dict[str, Any], name: str = "stdout") -> str:
    # A stored stream's text is a string or a list of lines ("".join takes both).
    return "".join("".join(output["text"]) for output in outputs(notebook) if output.get("name") == name)


def check_outputs(notebook: dict[str, Any]) -> None:
    errors = [output for output in outputs(notebook) if output["output_type"] == "error"]
    assert not errors, f"a cell failed: {errors[0].get('ename')}: {errors[0].get('evalue')}"
    assert any("image/png" in output.get("data", {}) for output in outputs(notebook)), "no figure among the outputs"


def test_there_are_notebooks():
    assert {path.name for path in NOTEBOOKS} >= {"results.ipynb", "systems_tour.ipynb"}


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_committed_notebook_is_executed(path):
    """What a reader sees without running anything: every cell's outputs, in one session, small, no warnings."""
    assert path.stat().st_size < MAX_BYTES, f"{path.name} is {path.stat().st_size / 1e6:.1f} MB"
    notebook = json.loads(path.read_text())
    first = notebook["cells"][0]
    assert first["cell_type"] == "markdown" and COMMAND in "".join(first["source"]), (
        f"{path.name} should start with a markdown cell naming the command that re-executes it ({COMMAND})"
    )
    counts = [cell["execution_count"] for cell in notebook["cells"] if cell["cell_type"] == "code"]
    # 1, 2, 3, ...: executed top to bottom in one kernel, not cell by cell by hand or left unexecuted.
    assert counts == list(range(1, len(counts) + 1)), f"{path.name} is not executed in order ({counts}): {COMMAND}"
    check_outputs(notebook)
    assert not stream_text(notebook, "stderr"), f"{path.name} stores warnings: {stream_text(notebook, 'stderr')[:500]}"


@pytest.mark.parametrize("path", NOTEBOOKS, ids=IDS)
def test_notebook_runs_in_a_kernel(path, tmp_path):
    """A fresh ``python3`` kernel runs every cell (magics, display hooks and all); a cell that raises fails here."""
    before = path.read_bytes()
    copy = tmp_path / path.name
    executor().execute(path, copy, cwd=tmp_path)
    assert path.read_bytes() == before, "the committed notebook was executed in place"
    check_outputs(json.loads(copy.read_text()))


# Slow: it trains four smoke runs in the kernel (82 s on one core of a 2-core AMD EPYC beside two training runs), and
# the default suite already runs results.ipynb in a kernel (test_notebook_runs_in_a_kernel).
@pytest.mark.slow
def test_results_notebook_without_committed_runs(tmp_path, monkeypatch):
    """A copy without the committed study: results.ipynb trains smoke runs, reports them, and says so."""
    monkeypatch.setenv("HYPERRL_RUNS", str(tmp_path / "no-runs"))
    monkeypatch.setenv("TMPDIR", str(tmp_path))  # the smoke runs and their report go to the kernel's temp folder
    copy = tmp_path / "results.ipynb"
    executor().execute(ROOT / "notebooks" / "results.ipynb", copy, cwd=tmp_path)
    notebook = json.loads(copy.read_text())
    check_outputs(notebook)
    text = stream_text(notebook)
    assert "training four smoke runs" in text and "drawn from these smoke runs" in text, text
    assert "made one with python -m hyperrl.report" in text, text
    assert list(tmp_path.glob("*/runs/gyre_param/hyperl/seed0/summary.json")), "no smoke run was trained"

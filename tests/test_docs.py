"""The documentation site builds with warnings as errors, so a docstring that breaks the API reference fails here."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


def test_docs_build_without_warnings(tmp_path):
    for module in ("sphinx", "furo", "myst_parser"):
        pytest.importorskip(module, reason=f"{module} is not installed: pip install -e '.[docs]' builds the docs")
    out = tmp_path / "html"
    # Exactly the documented command (docs/index.md), into a fresh folder so nothing is cached.
    result = subprocess.run(
        [sys.executable, "-m", "sphinx", "-W", "--keep-going", "-b", "html", str(ROOT / "docs"), str(out)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert result.returncode == 0, f"sphinx-build failed:\n{result.stderr[-4000:]}"
    for page in ("index", "getting-started", "architecture", "systems", "training", "evaluation", "results"):
        assert (out / f"{page}.html").is_file(), f"{page}.html was not built"
    api = (out / "api.html").read_text()
    # autodoc really imported the package: a public class of each layer has its entry in the reference.
    for name in (
        "hyperrl.envs.KSEnv",
        "hyperrl.nets.HyperActor",
        "hyperrl.report.load_runs",
        "hyperrl.evaluation.evaluate",
    ):
        assert f'id="{name}"' in api, f"{name} is missing from the API reference"

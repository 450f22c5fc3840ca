"""benchmarks/gpu_check.sh: bad input is one line and exit code 2; its CPU tiny mode runs end to end."""

from __future__ import annotations

import os
import subprocess
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[1] / "benchmarks" / "gpu_check.sh"


@pytest.mark.parametrize(
    "args",
    [["--bogus"], ["--device"], ["--device", "tpu"], ["--out"]],
)
def test_bad_arguments_fail_in_one_line(args):
    result = subprocess.run(["bash", str(SCRIPT), *args], capture_output=True, text=True, timeout=60)
    assert result.returncode == 2
    assert result.stdout == ""
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1


def test_a_non_empty_out_folder_is_refused(tmp_path):
    (tmp_path / "keep.txt").write_text("x")
    result = subprocess.run(
        ["bash", str(SCRIPT), "--device", "cpu", "--tiny", "--out", str(tmp_path)], capture_output=True, text=True
    )
    assert result.returncode == 2 and result.stderr.startswith("error: ")
    assert [p.name for p in tmp_path.iterdir()] == ["keep.txt"]


@pytest.mark.slow
def test_tiny_cpu_mode_runs_every_step(tmp_path):
    out = tmp_path / "check"
    # A loaded shared CPU is many times slower than an idle one: stretch the per-step timeouts.
    env = {**os.environ, "GPU_CHECK_TIMEOUT_SCALE": "4"}
    result = subprocess.run(
        ["bash", str(SCRIPT), "--device", "cpu", "--tiny", "--out", str(out)],
        capture_output=True,
        text=True,
        timeout=3600,
        env=env,
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    for line in (
        "passed",
        "speedup_vs_reference_batch1:",
        "td3_ratio_vs_plain_torch:",
        "projected_paper_protocol_hours:",
    ):
        assert line in result.stdout, line
    assert "skipped" not in result.stdout.split("benchmarks/envs.py")[0], "the cuda tests must run on CPU in tiny mode"
    assert sorted(p.name for p in (out / "slices").iterdir()) == ["gyre_param", "ks_param"]

"""The study: resumable at run granularity (``resume: auto``), launched as a Hydra multirun."""

from __future__ import annotations

import subprocess
import sys

import pytest
from smoke_config import ROOT, make_cfg
from test_train_resume import killed_after_checkpoints, read_rows

import hyperrl.training.train as trainer


def test_auto_resume_skips_a_finished_run(tmp_path):
    run_dir = tmp_path / "run"
    first = trainer.train(make_cfg("agent=td3", "resume=auto"), run_dir)
    stamps = {p.name: p.stat().st_mtime_ns for p in run_dir.iterdir()}
    again = trainer.train(make_cfg("agent=td3", "resume=auto"), run_dir)
    assert again["skipped"] and again["final_eval_return"] == first["final_eval_return"]
    assert {p.name: p.stat().st_mtime_ns for p in run_dir.iterdir()} == stamps  # nothing was touched


def test_auto_resume_continues_an_interrupted_run(tmp_path):
    trainer.train(make_cfg("agent=hyperl"), tmp_path / "full")
    reference = read_rows(tmp_path / "full" / "metrics.csv")
    with killed_after_checkpoints(2):
        trainer.train(make_cfg("agent=hyperl", "resume=auto"), tmp_path / "cut")
    assert not (tmp_path / "cut" / "summary.json").exists()
    summary = trainer.train(make_cfg("agent=hyperl", "resume=auto"), tmp_path / "cut")
    assert not summary.get("skipped")
    assert read_rows(tmp_path / "cut" / "metrics.csv") == reference


def test_auto_resume_refuses_a_folder_of_another_run(tmp_path):
    trainer.train(make_cfg("agent=td3", "resume=auto"), tmp_path)
    with pytest.raises(trainer.ConfigError, match="another configuration"):
        trainer.train(make_cfg("agent=td3", "seed=1", "resume=auto"), tmp_path)


def test_study_multirun_skips_finished_runs_when_run_again(tmp_path):
    """The study config as a user runs it, narrowed to two smoke runs in a temporary sweep folder."""
    command = [
        sys.executable, "train.py", "+study=param", "protocol=smoke", "seed=0", "env=gyre_param", "agent=td3,td3_nomu",
        f"hydra.sweep.dir={tmp_path}", "hydra.launcher.n_jobs=1", "-m",
    ]  # fmt: skip
    first = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert first.returncode == 0, first.stderr[-2000:]
    runs = [tmp_path / "gyre_param" / agent / "seed0" for agent in ("td3", "td3_nomu")]
    assert all((run / "summary.json").exists() and (run / "actor.pt").exists() for run in runs)
    metrics = [(run / "metrics.csv").read_bytes() for run in runs]
    (runs[1] / "summary.json").unlink()  # as if killed after its last checkpoint
    second = subprocess.run(command, cwd=ROOT, capture_output=True, text=True)
    assert second.returncode == 0, second.stderr[-2000:]
    log = second.stdout + second.stderr
    assert "skipped" in log and str(runs[0]) in log
    assert (runs[1] / "summary.json").exists()
    assert [(run / "metrics.csv").read_bytes() for run in runs] == metrics

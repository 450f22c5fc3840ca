"""Checkpoints and resume: an interrupted and resumed run reproduces the uninterrupted one."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from smoke_config import make_cfg

import hyperrl.trainer as trainer


def read_rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        row.pop("seconds")  # wall time is the one column that may differ
    return rows


class Interrupted(Exception):
    pass


@contextmanager
def killed_after_checkpoints(n: int) -> Iterator[None]:
    """Run the body (a ``train`` call) and interrupt it right after its ``n``-th checkpoint write."""
    real_save, saves = trainer._atomic_save, {"n": 0}

    def save_then_die(obj, path):
        real_save(obj, path)
        saves["n"] += 1
        if saves["n"] == n:
            raise Interrupted

    trainer._atomic_save = save_then_die
    try:
        with pytest.raises(Interrupted):
            yield
    finally:
        trainer._atomic_save = real_save


@pytest.mark.parametrize("env", ["gyre_param", "ks_param"])
def test_resume_after_checkpoint_matches_uninterrupted(tmp_path, env):
    cfg = make_cfg(f"env={env}", "agent=hyperl")
    trainer.train(cfg, tmp_path / "full")
    reference = read_rows(tmp_path / "full" / "metrics.csv")
    assert len(reference) == cfg.protocol.total_episodes

    with killed_after_checkpoints(2):
        trainer.train(cfg, tmp_path / "cut")
    assert len(read_rows(tmp_path / "cut" / "metrics.csv")) < len(reference)
    trainer.train(make_cfg(f"env={env}", "agent=hyperl", "resume=true"), tmp_path / "cut")
    assert read_rows(tmp_path / "cut" / "metrics.csv") == reference


def test_kill_between_metrics_and_checkpoint_loses_nothing(tmp_path, monkeypatch):
    cfg = make_cfg("agent=td3")
    trainer.train(cfg, tmp_path / "full")
    reference = read_rows(tmp_path / "full" / "metrics.csv")

    real_append = trainer.MetricsCSV.append
    calls = {"n": 0}

    def append_then_die(self, rows):
        real_append(self, rows)
        calls["n"] += 1
        if calls["n"] == 2:  # rows of iteration 2 are on disk, its checkpoint is not
            raise Interrupted

    monkeypatch.setattr(trainer.MetricsCSV, "append", append_then_die)
    with pytest.raises(Interrupted):
        trainer.train(cfg, tmp_path / "cut")
    monkeypatch.setattr(trainer.MetricsCSV, "append", real_append)
    ckpt = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=False)
    assert ckpt["progress"]["iteration"] == 1
    trainer.train(make_cfg("agent=td3", "resume=true"), tmp_path / "cut")
    assert read_rows(tmp_path / "cut" / "metrics.csv") == reference


def test_checkpoint_is_never_half_written(tmp_path, monkeypatch):
    cfg = make_cfg("agent=td3")
    real_save = torch.save
    calls = {"n": 0}

    def crash_mid_write(obj, fh, *args, **kwargs):
        calls["n"] += str(getattr(fh, "name", "")).endswith("checkpoint.pt.tmp")
        if calls["n"] == 2:
            fh.write(b"garbage")
            raise Interrupted
        return real_save(obj, fh, *args, **kwargs)

    monkeypatch.setattr(torch, "save", crash_mid_write)
    with pytest.raises(Interrupted):
        trainer.train(cfg, tmp_path)
    monkeypatch.setattr(torch, "save", real_save)
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=False)  # the first, intact checkpoint
    assert ckpt["progress"]["iteration"] == 1

"""Checkpoints and resume: an interrupted and resumed run reproduces the uninterrupted one."""

from __future__ import annotations

import csv
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from smoke_config import make_cfg

import hyperrl.training.collection as collection
import hyperrl.training.persistence as persistence
import hyperrl.training.train as trainer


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
    real_save, saves = persistence.save_atomically, {"n": 0}

    def save_then_die(obj, path):
        real_save(obj, path)
        saves["n"] += 1
        if saves["n"] == n:
            raise Interrupted

    persistence.save_atomically = save_then_die
    try:
        with pytest.raises(Interrupted):
            yield
    finally:
        persistence.save_atomically = real_save


def assert_resume_matches_uninterrupted(tmp_path: Path, *overrides: str) -> list[dict[str, str]]:
    cfg = make_cfg(*overrides)
    trainer.train(cfg, tmp_path / "full")
    reference = read_rows(tmp_path / "full" / "metrics.csv")
    assert len(reference) == cfg.protocol.total_episodes

    with killed_after_checkpoints(2):
        trainer.train(cfg, tmp_path / "cut")
    assert len(read_rows(tmp_path / "cut" / "metrics.csv")) < len(reference)
    trainer.train(make_cfg(*overrides, "resume=true"), tmp_path / "cut")
    assert read_rows(tmp_path / "cut" / "metrics.csv") == reference
    return reference


@pytest.mark.parametrize("reset_at_each_iter", ["true", "false"])
@pytest.mark.parametrize("env", ["gyre_param", "ks_param"])
def test_resume_after_checkpoint_matches_uninterrupted(tmp_path, env, reset_at_each_iter):
    assert_resume_matches_uninterrupted(
        tmp_path, f"env={env}", "agent=hyperl", f"collector.reset_at_each_iter={reset_at_each_iter}"
    )


def test_iterations_that_would_start_mid_episode_are_reset_and_resume_exactly(tmp_path, monkeypatch):
    """A wide gyre goal ends episodes early, so some collections end with an env mid-episode."""
    resets = {"n": 0}
    real_reset = collection.Collector.reset

    def counted_reset(self, *args, **kwargs):
        resets["n"] += 1
        return real_reset(self, *args, **kwargs)

    monkeypatch.setattr(collection.Collector, "reset", counted_reset)
    rows = assert_resume_matches_uninterrupted(
        tmp_path, "env=gyre_param", "env.goal_tolerance=0.3", "agent=td3", "collector.reset_at_each_iter=false"
    )
    assert any(int(row["length"]) < 12 for row in rows)  # episodes did end early
    assert resets["n"] > 0  # and the trainer reset the collections they left mid-episode


@pytest.mark.parametrize(("reset_at_each_iter", "per_iteration"), [("true", 2), ("false", 1)])
def test_ks_collections_burn_in_once_without_a_reset_at_each_iteration(
    tmp_path, monkeypatch, reset_at_each_iter, per_iteration
):
    from hyperrl.envs import KSEnv

    envs, burn_ins = [], {}
    real_make_env, real_reset_rows = trainer.make_env, KSEnv._reset_rows

    def recorded_make_env(*args, **kwargs):
        envs.append(real_make_env(*args, **kwargs))  # the training env first, then the evaluation env
        return envs[-1]

    def counted(self, rows, state):
        burn_ins[id(self)] = burn_ins.get(id(self), 0) + (state is None)
        return real_reset_rows(self, rows, state)

    monkeypatch.setattr(trainer, "make_env", recorded_make_env)
    monkeypatch.setattr(KSEnv, "_reset_rows", counted)
    cfg = make_cfg("env=ks_param", "agent=td3", f"collector.reset_at_each_iter={reset_at_each_iter}")
    summary = trainer.train(cfg, tmp_path)
    iterations = summary["episodes"] // cfg.protocol.n_envs
    # the collector's construction-time reset, then each iteration's resets
    assert burn_ins[id(envs[0])] == 1 + per_iteration * iterations


def test_kill_between_metrics_and_checkpoint_loses_nothing(tmp_path, monkeypatch):
    cfg = make_cfg("agent=td3")
    trainer.train(cfg, tmp_path / "full")
    reference = read_rows(tmp_path / "full" / "metrics.csv")

    real_append = persistence.MetricsCSV.append
    calls = {"n": 0}

    def append_then_die(self, rows):
        real_append(self, rows)
        calls["n"] += 1
        if calls["n"] == 2:  # rows of iteration 2 are on disk, its checkpoint is not
            raise Interrupted

    monkeypatch.setattr(persistence.MetricsCSV, "append", append_then_die)
    with pytest.raises(Interrupted):
        trainer.train(cfg, tmp_path / "cut")
    monkeypatch.setattr(persistence.MetricsCSV, "append", real_append)
    ckpt = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)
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
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)  # the first, intact checkpoint
    assert ckpt["progress"]["iteration"] == 1

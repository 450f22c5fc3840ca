"""The training pipeline end to end: smoke runs of every agent on every env, errors, and sweeps."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from smoke_config import ROOT, make_cfg

from hyperrl.common.machine import machine_record
from hyperrl.evaluation.rollouts import episode_sums
from hyperrl.training.persistence import METRIC_COLUMNS
from hyperrl.training.train import train

AGENTS = ["hyperl", "td3", "td3_huber", "td3_2layers", "td3_nomu"]
ENVS = ["gyre", "gyre_param", "ks", "ks_param"]


@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("agent", AGENTS)
def test_smoke_run_every_agent_on_every_env(tmp_path, agent, env):
    cfg = make_cfg(
        f"env={env}", f"agent={agent}", "protocol.n_envs=3", "protocol.total_episodes=6", "protocol.warmup_episodes=3"
    )
    summary = train(cfg, tmp_path)
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == METRIC_COLUMNS
    assert len(rows) == summary["episodes"] >= 6
    assert [int(r["episode"]) for r in rows] == list(range(1, len(rows) + 1))
    for r in rows:
        assert float(r["return"]) == pytest.approx(
            -(float(r["state_cost"]) + float(r["action_cost"])), rel=1e-4, abs=1e-4
        )
    assert int(rows[-1]["updates"]) == 3 * 3  # updates_per_episode x the episodes after warm-up
    evals = [r for r in rows if r["eval_return_mean"]]
    assert len(evals) >= 1 and summary["final_eval_return"] == pytest.approx(
        float(evals[-1]["eval_return_mean"]), rel=1e-5
    )
    for name in ("checkpoint.pt", "config.yaml", "summary.json"):
        assert (tmp_path / name).exists()
    assert json.loads((tmp_path / "summary.json").read_text())["machine"] == machine_record()
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert {"loss", "optimizers", "buffer", "rng", "progress", "config"} <= set(ckpt)
    assert any(k.startswith("target_") for k in ckpt["loss"])


def test_episode_sums_splits_rows_at_done():
    values = torch.arange(1.0, 9.0).reshape(2, 4, 1)  # rows [1,2,3,4] and [5,6,7,8]
    done = torch.tensor([[False, True, False, True], [True, False, False, False]])
    sums, lengths, end = episode_sums(values, done)
    # time-major: (env 1, t=0), (env 0, t=1), (env 0, t=3); env 1's unfinished tail is dropped
    assert sums.squeeze(-1).tolist() == [5.0, 3.0, 7.0]
    assert lengths.tolist() == [1, 2, 2]
    assert end.tolist() == [0, 1, 3]


def test_wandb_offline_writes_locally(tmp_path):
    pytest.importorskip("wandb")
    cfg = make_cfg("agent=td3", "logger.wandb.mode=offline", "protocol.total_episodes=4")
    env = {"WANDB_MODE": "offline"}
    old = {k: os.environ.get(k) for k in env}
    os.environ.update(env)
    try:
        train(cfg, tmp_path)
    finally:
        for k, v in old.items():
            if v is None:
                os.environ.pop(k, None)
    assert list((tmp_path / "wandb").glob("offline-run-*")), "no offline wandb run was written"


def run_cli(*args: str, cwd: Path = ROOT, timeout: int = 240) -> subprocess.CompletedProcess:
    env = {**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", "HYDRA_FULL_ERROR": "0"}
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args],
        cwd=cwd,
        env=env,
        capture_output=True,
        text=True,
        timeout=timeout,
    )


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["env=nope"], "unknown env 'nope'"),
        (["agent=nope"], "unknown agent 'nope'"),
        (["env=ks_param", "env.nu_range=[0.25,-0.25]"], "nu_range is reversed"),
        (["env.A_range=[0.4,0.1]"], "A_range is reversed"),
        (["protocol.eval_every=0"], "protocol.eval_every must be >= 1"),
        (["resume=true"], "no checkpoint.pt"),
        pytest.param(
            ["device=cuda"],
            "no CUDA GPU",
            marks=pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present"),
        ),
    ],
)
def test_bad_input_fails_in_one_line(tmp_path, args, message):
    result = run_cli("protocol=smoke", f"hydra.run.dir={tmp_path}", *args)
    assert result.returncode != 0
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert not (tmp_path / "metrics.csv").exists()


@pytest.mark.parametrize(
    "launcher",
    [[], ["hydra/launcher=joblib", "hydra.launcher.n_jobs=2", "torch_threads=1"]],
    ids=["sequential", "joblib"],
)
def test_multirun_sweep_writes_one_folder_per_seed(tmp_path, launcher):
    result = run_cli(
        "protocol=smoke",
        "agent=td3",
        "seed=0,1",
        "logger.progress=false",
        f"hydra.sweep.dir={tmp_path}",
        *launcher,
        "-m",
    )
    assert result.returncode == 0, result.stderr[-2000:]
    summaries = sorted(tmp_path.rglob("summary.json"))
    assert len(summaries) == 2
    assert sorted(json.loads(p.read_text())["seed"] for p in summaries) == [0, 1]
    for p in summaries:
        assert (p.parent / "metrics.csv").exists()


def test_a_frames_budget_counts_full_length_episodes_of_frames(tmp_path):
    # Hopper's episodes end when it falls: counted in finished episodes, a run of such an env ends in its warm-up.
    cfg = make_cfg("env=gyre_param", "agent=td3", "protocol.budget=frames", "protocol.total_episodes=6")
    summary = train(cfg, tmp_path)
    n_envs, steps = cfg.protocol.n_envs, cfg.protocol.max_steps
    assert summary["frames"] == 3 * n_envs * steps  # ceil(6 / n_envs) collections, whatever the goals ended
    assert summary["updates"] == cfg.protocol.updates_per_episode * n_envs * 2  # the two after the warm-up's
    assert summary["final_eval_return"] is not None


def test_a_frames_budget_is_refused_for_agents_that_count_episodes(tmp_path):
    from hyperrl.common.errors import ConfigError

    cfg = make_cfg("env=gyre_param", "agent=shac", "protocol.budget=frames")
    with pytest.raises(ConfigError, match="protocol.budget=frames is for the replay-buffer agents"):
        train(cfg, tmp_path)
    with pytest.raises(ConfigError, match="protocol.budget must be one of episodes, frames"):
        train(make_cfg("protocol.budget=steps"), tmp_path / "b")
    assert not any(tmp_path.iterdir())

"""Files we load cannot run code, and the machine's faults and the inputs of its table are one line.

A crafted pickle payload in ``actor.pt`` or ``checkpoint.pt`` is refused by every reader (the library, the three
command lines) before any of its objects is built: the marker file its ``__reduce__`` would create never appears.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from smoke_config import ROOT
from test_bad_input import one_error_line, run_train, snapshot

from hyperrl.agents import AgentConfig
from hyperrl.agents.policy import load_policy, read_policy_record
from hyperrl.envs import GyreEnv, KSEnv

REFUSED = "holds objects other than tensors and plain values"


class Payload:
    """What an attacker pickles: unpickling it calls ``os.system``."""

    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


@pytest.fixture
def marker(tmp_path) -> Path:
    return tmp_path / "payload-ran"


def crafted_run(folder: Path, marker: Path, file: str) -> Path:
    """A run folder whose ``file`` (actor.pt or checkpoint.pt) carries the payload, beside a plausible config.

    With a checkpoint it is an interrupted run (no summary.json) of ``protocol=smoke agent=td3 seed=0``.
    """
    folder.mkdir(parents=True, exist_ok=True)
    config = "env: {name: gyre_param, system: gyre}\nagent: {name: td3}\nprotocol: {name: smoke}\nseed: 0\n"
    (folder / "config.yaml").write_text(config)
    record = {"format": 1, "agent": "td3", "payload": Payload(marker)}
    if file == "checkpoint.pt":
        record = dict.fromkeys(("config", "loss", "optimizers", "buffer", "rng", "progress"), Payload(marker))
    else:
        (folder / "summary.json").write_text("{}")
    torch.save(record, folder / file)
    return folder / file


def run_module(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", module, *args],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)},
        capture_output=True,
        text=True,
        timeout=300,
    )


# ---------------------------------------------------------------------------- nothing we load runs code
def test_load_policy_refuses_a_payload_in_actor_pt(tmp_path, marker):
    actor = crafted_run(tmp_path / "run", marker, "actor.pt")
    for path in (actor, actor.parent):
        with pytest.raises(ValueError) as err:
            load_policy(path)
        assert str(err.value) == f"{actor} is not a hyperrl policy file: it {REFUSED}"
    assert not marker.exists()


def test_policy_of_a_folder_with_only_a_crafted_checkpoint_is_refused(tmp_path, marker):
    checkpoint = crafted_run(tmp_path / "run", marker, "checkpoint.pt")
    with pytest.raises(ValueError) as err:
        read_policy_record(checkpoint.parent)  # _from_checkpoint: the checks of resume
    line = str(err.value)
    assert line.startswith(f"{checkpoint} is not a checkpoint written by hyperrl.training: it {REFUSED}")
    assert "\n" not in line
    assert not marker.exists()


@pytest.mark.parametrize("module", ["hyperrl.evaluate", "hyperrl.control"])
def test_cli_refuses_a_payload_in_actor_pt(tmp_path, marker, module):
    actor = crafted_run(tmp_path / "run", marker, "actor.pt")
    extra = ["--cells", "1", "--no-rollouts"] if module == "hyperrl.evaluate" else ["--episodes", "1"]
    result = run_module(module, str(actor.parent), "--out", str(tmp_path / "out"), *extra)
    assert result.returncode == 2
    assert f"{actor} is not a hyperrl policy file: it {REFUSED}" in one_error_line(result.stderr)
    assert not marker.exists()
    assert not (tmp_path / "out").exists()


def test_train_resume_refuses_a_payload_in_checkpoint_pt(tmp_path, marker):
    checkpoint = crafted_run(tmp_path / "run", marker, "checkpoint.pt")
    before = snapshot(checkpoint.parent)
    result = run_train("protocol=smoke", "agent=td3", "resume=true", f"hydra.run.dir={checkpoint.parent}")
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    assert f"{checkpoint} is not a checkpoint written by hyperrl.training: it {REFUSED}" in line
    assert not marker.exists()
    assert snapshot(checkpoint.parent) == before


COMMITTED_ACTORS = sorted((ROOT / "docs" / "results").rglob("actor.pt"))


@pytest.mark.skipif(not COMMITTED_ACTORS, reason="no committed run folders")
def test_every_committed_policy_file_still_loads():
    for path in COMMITTED_ACTORS:
        policy = load_policy(path)
        assert policy.record["agent"] == OmegaConf.load(path.parent / "config.yaml").agent.name, path


# ---------------------------------------------------------------------------- the table, as a user types it
@pytest.mark.parametrize(
    ("args", "expected"),
    [
        (["hydra.run.dir=/proc/hyperrl-run"], ["hydra.run.dir=/proc/hyperrl-run cannot be created", "Errno 2"]),
        (["seed=99999999999999999999"], ["seed must be an integer in [0, 2**63 - 1]", "99999999999999999999"]),
        (["seed=-1"], ["seed must be an integer in [0, 2**63 - 1], got -1"]),
        (["agent=td3", "agent.exploration_sigma=-1"], ["agent.exploration_sigma must be a finite number >= 0"]),
    ],
    ids=["run_dir=/proc", "seed=huge", "seed=-1", "exploration_sigma=-1"],
)
def test_table_row_fails_in_one_line(tmp_path, args, expected):
    run_dir = tmp_path / "run"
    with_dir = args if any(a.startswith("hydra.run.dir") for a in args) else [*args, f"hydra.run.dir={run_dir}"]
    result = run_train("protocol=smoke", *with_dir)
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    for word in expected:
        assert word in line
    assert not run_dir.exists()


def test_evaluate_out_in_proc_fails_in_one_line_before_any_work(tmp_path):
    run = tmp_path / "run"
    run.mkdir()
    (run / "config.yaml").write_text("env: {name: gyre_param, system: gyre}\nagent: {name: td3}\nseed: 0\n")
    (run / "actor.pt").write_bytes(b"")  # never read: the output folder is checked first
    result = run_module("hyperrl.evaluate", str(run), "--out", "/proc/hyperrl-x")
    assert result.returncode == 2
    assert "--out /proc/hyperrl-x cannot be created: [Errno 2]" in one_error_line(result.stderr)


# ---------------------------------------------------------------------------- sign constraints, in-process
@pytest.mark.parametrize(
    ("key", "value", "rule"),
    [
        ("exploration_sigma", -1.0, ">= 0"),
        ("policy_noise", -0.1, ">= 0"),
        ("noise_clip", float("nan"), ">= 0"),
        ("actor_lr", 0.0, "> 0"),
        ("critic_lr", float("inf"), "> 0"),
        ("alpha_init", -1.0, "> 0"),
        ("tau", 1.5, "in (0, 1]"),
        ("gamma", -0.1, "in [0, 1]"),
        ("policy_delay", 0, ">= 1"),
    ],
)
def test_agent_config_sign_constraints_name_the_key(key, value, rule):
    with pytest.raises(ValueError) as err:
        AgentConfig(**{key: value}).validate()
    assert str(err.value).startswith(f"agent.{key} must ") and rule in str(err.value)


@pytest.mark.parametrize(
    ("factory", "message"),
    [
        (lambda: GyreEnv(A_range=(-0.1, 0.1)), "GyreEnv: A_range must lie in [0, inf)"),
        (lambda: GyreEnv(omega_range=(-1.0, 1.0)), "GyreEnv: omega_range must lie in [0, inf)"),
        (lambda: GyreEnv(speed=-0.2), "GyreEnv: speed must be a non-negative number"),
        (lambda: GyreEnv(goal_tolerance=-1e-3), "GyreEnv: goal_tolerance must be a non-negative number"),
        (lambda: GyreEnv(dt=-0.1), "GyreEnv: dt must be a positive finite number"),
        (lambda: GyreEnv(seed=-1), "GyreEnv: seed must be an integer in [0, 2**63 - 1], got -1"),
        (lambda: KSEnv(init_amplitude=-0.1, burn_in=0.0), "KSEnv: init_amplitude must be a finite number >= 0"),
        (lambda: KSEnv(alpha=float("inf"), burn_in=0.0), "KSEnv: alpha must be a finite number >= 0"),
        (lambda: KSEnv(actuator_width=-0.8, burn_in=0.0), "actuator_width must be positive"),
        (lambda: KSEnv(length=0.0, burn_in=0.0), "length must be positive"),
    ],
)
def test_env_sign_constraints_name_the_key(factory, message):
    with pytest.raises(ValueError) as err:
        factory()
    assert message in str(err.value) and "\n" not in str(err.value)

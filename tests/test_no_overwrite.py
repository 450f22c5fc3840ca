"""No run is ever overwritten unasked: another config's run is refused, the same config's does what resume says.

The two commands a user types (a second seed into a finished folder, a sweep whose jobs share a folder) run
through ``train.py`` as subprocesses; the rest of the decision table runs ``train`` in-process on one
finished smoke run and one interrupted one.
"""

from __future__ import annotations

import shutil
from pathlib import Path

import pytest
from smoke_config import make_cfg
from test_bad_input import one_error_line, run_train, snapshot

from hyperrl.common.errors import ConfigError
from hyperrl.common.run_folder import CHECKPOINT_FILE, SUMMARY_FILE
from hyperrl.training.persistence import config_differences
from hyperrl.training.train import train

QUIET = ("logger.wandb.mode=disabled", "logger.progress=false")


@pytest.fixture(scope="module")
def finished_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("finished") / "run"
    train(make_cfg("agent=td3", "seed=0"), run_dir)
    return run_dir


@pytest.fixture(scope="module")
def interrupted_run(tmp_path_factory, finished_run) -> Path:
    """The finished run without its summary: what a kill after the last checkpoint leaves."""
    run_dir = tmp_path_factory.mktemp("interrupted") / "run"
    shutil.copytree(finished_run, run_dir)
    (run_dir / SUMMARY_FILE).unlink()
    return run_dir


def test_a_second_seed_into_a_finished_folder_is_refused_and_changes_nothing(finished_run):
    before = snapshot(finished_run)
    result = run_train("protocol=smoke", "agent=td3", "seed=5", f"hydra.run.dir={finished_run}", *QUIET)
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    assert "another configuration" in line and "seed: 0 in the run, 5 now" in line and "overwrite=true" in line
    assert snapshot(finished_run) == before


def test_a_sweep_whose_jobs_share_a_folder_is_refused_before_any_job(tmp_path):
    sweep = tmp_path / "sweep"
    result = run_train(
        "protocol=smoke", "seed=0,1", f"hydra.sweep.dir={sweep}", "hydra.sweep.subdir=same", *QUIET, "-m"
    )
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    assert f"{sweep / 'same'}" in line and "#0" in line and "#1" in line and "seed 1" in line
    assert not sweep.exists()


def test_the_default_sweep_folders_keep_swept_keys_apart(tmp_path):
    """A sweep over a key the folder names do not show (a learning rate) still gives each job its own folder."""
    from hyperrl.training.preflight import compose_runs

    runs = compose_runs(["agent=td3", "agent.actor_lr=1e-4,3e-4", f"hydra.sweep.dir={tmp_path}", "-m"])
    folders = [run_dir for _, run_dir in runs]
    assert len(set(folders)) == len(folders) == 2
    assert all("agent.actor_lr=" in str(folder) for folder in folders)


@pytest.mark.parametrize(
    ("overrides", "expected"),
    [
        (["seed=1"], "seed: 0 in the run, 1 now"),
        (["agent.actor_lr=0.5"], "agent.actor_lr: 0.0003 in the run, 0.5 now"),
        (["agent=sac"], "agent.name: td3 in the run, sac now"),
        (["protocol.batch_size=8"], "protocol.batch_size: 16 in the run, 8 now"),
    ],
)
@pytest.mark.parametrize("resume", ["auto", "true", "false"])
def test_another_configuration_is_refused_whatever_resume_says(
    finished_run, interrupted_run, overrides, expected, resume
):
    for run_dir in (finished_run, interrupted_run):
        before = snapshot(run_dir)
        with pytest.raises(ConfigError) as err:
            train(make_cfg("agent=td3", "seed=0", *overrides, f"resume={resume}"), run_dir, check_only=True)
        assert expected in str(err.value) and "overwrite=true" in str(err.value)
        assert snapshot(run_dir) == before


def test_the_same_configuration_does_what_resume_says(finished_run, interrupted_run):
    cfg = lambda resume: make_cfg("agent=td3", "seed=0", f"resume={resume}")  # noqa: E731
    assert train(cfg("auto"), finished_run)["skipped"] and train(cfg("true"), finished_run)["skipped"]
    with pytest.raises(ConfigError, match="resume=false but .* holds a finished run of this configuration"):
        train(cfg("false"), finished_run, check_only=True)
    with pytest.raises(ConfigError, match="resume=false but .* holds an interrupted run of this configuration"):
        train(cfg("false"), interrupted_run, check_only=True)
    assert train(cfg("auto"), interrupted_run, check_only=True) == {"checked": True, "resume": True}


def test_overwrite_removes_the_old_run_as_a_whole(finished_run, tmp_path):
    run_dir = tmp_path / "run"
    shutil.copytree(finished_run, run_dir)
    (run_dir / "notes.txt").write_text("mine")
    train(make_cfg("agent=td3", "seed=0", "protocol.total_episodes=4", "overwrite=true"), run_dir, check_only=True)
    assert snapshot(run_dir) == snapshot(finished_run) | {"notes.txt": b"mine"}  # the preflight removes nothing
    summary = train(make_cfg("agent=td3", "seed=3", "protocol.total_episodes=4", "overwrite=true"), run_dir)
    assert summary["seed"] == 3 and summary["episodes"] == 4
    assert (run_dir / CHECKPOINT_FILE).exists() and (run_dir / "notes.txt").read_text() == "mine"
    with pytest.raises(ConfigError, match="overwrite=true starts the run over"):
        train(make_cfg("agent=td3", "overwrite=true", "resume=true"), run_dir, check_only=True)


def test_config_differences_name_each_key_with_both_values():
    run = {"seed": 0, "params_source": "true", "env": {"name": "gyre", "eps": 0.25}, "agent": {"name": "td3"}}
    now = run | {"env": {"name": "gyre", "eps": 0.3, "new_key": 1}}  # a new key takes its default in the run
    assert config_differences(run, now) == ["env.eps: 0.25 in the run, 0.3 now"]

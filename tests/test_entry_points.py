"""``hyperrl-train``, ``python -m hyperrl.train`` and ``python train.py``: one command, from any folder.

Each is run as a user would, from a folder outside the repository with a ``--config-dir`` of that user's own, in a
subprocess: a single run, a Hydra multirun, and bad input (one ``error:`` line, exit code 2, nothing written).
"""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import hydra
import pytest

from hyperrl.training.preflight import CONF, HYDRA_CHECKED

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = shutil.which("hyperrl-train")


def user_folder(tmp_path: Path) -> tuple[Path, Path]:
    """A user's project folder with a config dir holding an env of their own (the gyre under another name)."""
    project, conf = tmp_path / "project", tmp_path / "project" / "my_conf"
    (conf / "env").mkdir(parents=True)
    text = (CONF / "env" / "gyre_param.yaml").read_text().replace("name: gyre_param", "name: my_gyre")
    (conf / "env" / "my_gyre.yaml").write_text(text)
    return project, conf


def run(command: list[str], cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(command, cwd=cwd, capture_output=True, text=True, timeout=600)


SMOKE = ["agent=hyperl", "protocol=smoke", "logger.progress=false", "logger.wandb.mode=disabled"]


def test_the_preflight_runs_on_the_hydra_it_was_checked_on():
    # compose_runs uses hydra._internal (no public API expands a sweep as its launcher will): on another
    # hydra-core release it may compose differently, so this fails until it is checked there and the range moved.
    low, high = HYDRA_CHECKED
    version = tuple(int(part) for part in hydra.__version__.split(".")[:2])
    assert tuple(map(int, low.split("."))) <= version < tuple(map(int, high.split("."))), hydra.__version__


def test_the_package_configs_are_found_from_the_installed_package():
    assert (CONF / "config.yaml").is_file() and CONF == ROOT / "conf"


@pytest.mark.skipif(SCRIPT is None, reason="the console script is installed by pip install -e .")
def test_hyperrl_train_trains_from_a_users_folder_with_their_config_dir(tmp_path):
    project, conf = user_folder(tmp_path)
    result = run([SCRIPT, "--config-dir", str(conf), "env=my_gyre", *SMOKE, "hydra.run.dir=runs/one"], project)
    assert result.returncode == 0, result.stderr[-2000:]
    summary = json.loads((project / "runs" / "one" / "summary.json").read_text())
    assert summary["env"] == "my_gyre" and summary["episodes"] == 6
    assert (project / "runs" / "one" / "train.log").is_file()  # the job's name is train, whichever entry point


def test_python_m_hyperrl_train_runs_a_multirun_with_a_users_config_dir(tmp_path):
    project, conf = user_folder(tmp_path)
    command = [sys.executable, "-m", "hyperrl.train", "--config-dir", str(conf), "env=my_gyre", *SMOKE,
               "hydra.sweep.dir=sweep", "-m", "seed=0,1"]  # fmt: skip
    result = run(command, project)
    assert result.returncode == 0, result.stderr[-2000:]
    summaries = sorted((project / "sweep").rglob("summary.json"))
    assert [json.loads(p.read_text())["seed"] for p in summaries] == [0, 1]


SLOW = pytest.mark.slow


@pytest.mark.parametrize(  # the same main behind each: one in the default suite
    "entry", [pytest.param("script", marks=SLOW), "module", pytest.param("train.py", marks=SLOW)]
)
def test_each_entry_point_gives_bad_input_one_line_before_any_work(tmp_path, entry):
    project, conf = user_folder(tmp_path)
    if entry == "script" and SCRIPT is None:
        pytest.skip("the console script is installed by pip install -e .")
    head = {"script": [SCRIPT], "module": [sys.executable, "-m", "hyperrl.train"],
            "train.py": [sys.executable, str(ROOT / "train.py")]}[entry]  # fmt: skip
    result = run([*head, "--config-dir", str(conf), "env=my_gyre", "protocol.n_envs=0"], project)
    assert result.returncode == 2 and result.stdout == ""
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1, result.stderr
    assert "protocol.n_envs must be >= 1" in result.stderr
    assert sorted(p.name for p in project.iterdir()) == ["my_conf"]  # nothing written

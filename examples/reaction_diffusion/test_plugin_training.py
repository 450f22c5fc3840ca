"""A system the library has never seen, through the standard commands: train, load, evaluate, report, MPC, gap to LQR.

Every command runs as a user runs it: a subprocess with this folder on ``PYTHONPATH`` and the env yaml in
``--config-dir``; nothing inside ``hyperrl/`` names the system.
"""

from __future__ import annotations

import csv
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from reaction_diffusion import ReactionDiffusionEnv

import hyperrl
from hyperrl.envs import make_env

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(ROOT), str(HERE), os.environ.get("PYTHONPATH", "")]),
    "OMP_NUM_THREADS": "1",
}
TRAIN = [sys.executable, str(ROOT / "train.py"), "--config-dir", str(HERE / "conf"), "env=reaction_diffusion"]
QUIET = ["protocol=smoke", "logger.wandb.mode=disabled", "logger.progress=false", "device=cpu"]


def run(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([*args], cwd=cwd, env=ENV, capture_output=True, text=True, timeout=300)


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("rd") / "runs" / "hyperl"
    proc = run(*TRAIN, "agent=hyperl", *QUIET, f"hydra.run.dir={run_dir}")
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert (run_dir / "summary.json").exists()
    return run_dir


def test_the_trained_policy_and_its_env_rebuild_from_the_run(trained):
    policy = hyperrl.load_policy(trained)
    assert policy.record["env"]["system"] == "reaction_diffusion.ReactionDiffusionEnv"
    env = make_env(policy.record["env"], batch_size=3, seed=0)
    assert isinstance(env, ReactionDiffusionEnv) and env.max_steps == 50
    rollout = env.rollout(env.max_steps, policy)
    assert rollout["next", "reward"].shape == (3, 50, 1) and torch.isfinite(rollout["next", "reward"]).all()


@pytest.mark.slow  # 33 s: three CLIs on the trained run; the training through train.py stays in the default suite
def test_evaluate_report_and_the_gap_to_lqr_run_on_it(trained, tmp_path):
    out = tmp_path / "eval"
    proc = run(sys.executable, "-m", "hyperrl.evaluate", str(trained), "--out", str(out), "--cells", "2",
               "--episodes-per-cell", "2")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(out / "generalization.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert len(rows) == 4 and {"lam", "c", "return_mean"} <= set(rows[0])
    assert {float(r["lam"]) for r in rows} == {0.0, 0.8}  # the class's map_axes
    proc = run(sys.executable, "-m", "hyperrl.report", str(trained.parent), "--out", str(tmp_path / "report"))
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "reaction_diffusion" in (tmp_path / "report" / "results.csv").read_text()
    gap_dir = tmp_path / "gap"
    proc = run(sys.executable, str(HERE / "gap.py"), str(trained), "--out", str(gap_dir), "--cells", "2",
               "--episodes-per-cell", "3")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(gap_dir / "gap.csv") as fh:
        cells = list(csv.DictReader(fh))
    assert len(cells) == 4 and (gap_dir / "gap_hyperl.png").stat().st_size > 0
    for cell in cells:
        lqr, bound, random = (float(cell[k]) for k in ("lqr_return_mean", "bound_mean", "random_return_mean"))
        agent = float(cell["return_mean"])
        assert random < lqr <= bound + 1e-4 * abs(bound)  # LQR beats random and never beats the optimum
        assert float(cell["gap"]) == pytest.approx((agent - random) / (lqr - random), rel=1e-4)
        mpc = float(cell["mpc_return_mean"])  # MPC through the transition: close to the optimum, never past it
        assert random < mpc <= bound + 1e-4 * abs(bound) and float(cell["mpc_cost_ratio"]) < 1.1


def test_control_plans_for_it_through_its_transition(trained, tmp_path):
    """``python -m hyperrl.control`` on the user's system: MPC through the class's transition, no planning model."""
    out = tmp_path / "oc"
    proc = run(sys.executable, "-m", "hyperrl.control", str(trained), "--episodes", "2", "--out", str(out),
               "--max-steps", "10", "--mpc-horizon", "5", "--mpc-iterations", "3")  # fmt: skip
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(out / "oc_gap.csv") as fh:
        rows = {row["agent"]: row for row in csv.DictReader(fh)}
    assert list(rows) == ["hyperl", "mpc", "zero", "random"]  # no open loop by default for a generic model
    assert float(rows["mpc"]["return_mean"]) > float(rows["random"]["return_mean"])


def _preflight_error(*overrides: str) -> str:
    sys.path.insert(0, str(ROOT))
    from hyperrl.common.errors import ConfigError
    from hyperrl.training.preflight import preflight

    with pytest.raises(ConfigError) as err:
        preflight(["--config-dir", str(HERE / "conf"), "env=reaction_diffusion", "agent=hyperl", *QUIET, *overrides])
    return str(err.value)


@pytest.mark.parametrize(
    "override, message",
    [
        ("+env.lam_rnge=[0,1]", "env.lam_rnge: unknown key; ReactionDiffusionEnv takes lam_range, c_range, "),
        ("env.alpha=much", "env.alpha=much: expected a number (float), got 'much' (str)"),
        ("env.system=nowhere.Env", "cannot import 'nowhere' for 'nowhere.Env'"),
        ("env.system=hyperrl.envs.make_env", "env system 'hyperrl.envs.make_env' is not a subclass of"),
        ("env.lam_range=[0.6,0.2]", "ReactionDiffusionEnv: lam_range is reversed"),
    ],
)
def test_a_bad_user_env_yaml_is_one_line_before_any_work(override, message):
    line = _preflight_error(override)
    assert line.startswith(message) and "\n" not in line, line


def test_the_command_line_reports_a_bad_key_in_one_line_and_writes_nothing(tmp_path):
    proc = run(*TRAIN, "agent=hyperl", *QUIET, "+env.gain_rnge=[0,1]", f"hydra.run.dir={tmp_path / 'run'}")
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: env.gain_rnge: unknown key; ReactionDiffusionEnv takes lam_range")
    assert proc.stderr.count("\n") == 1 and not (tmp_path / "run").exists()

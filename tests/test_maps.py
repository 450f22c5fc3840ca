"""Generalization curves: a one-parameter system (or one named axis) gets the return against its parameter,
inside and outside the training range, in one batched rollout, with the maps' CSV columns and a figure."""

from __future__ import annotations

import csv
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from smoke_config import ROOT

from hyperrl.agents.policy import load_policy
from hyperrl.envs import KSEnv
from hyperrl.evaluation.command import main as evaluate
from hyperrl.evaluation.maps import GridAxis, curve_range, evaluate_grid, map_axes

PENDULUM_M = {
    "name": "pendulum_m", "system": "gym", "env_id": "Pendulum-v1", "max_steps": 200,
    "parameters": {"m": {"range": [0.5, 2.0], "attribute": "m"}},
}  # fmt: skip
GYRE_RUN = ROOT / "docs/results/cpu-quick/runs/gyre_param/td3/seed0"


class CurveKS(KSEnv):
    """A user's class that declares a one-axis default: a curve over nu."""

    system_name = None
    map_axes = (("nu", -1.0, 1.0),)


def test_the_axes_of_a_curve():
    assert map_axes(PENDULUM_M) == (GridAxis("m", 0.25, 2.75),)  # the training range widened, kept positive
    assert map_axes({"system": f"{__name__}.CurveKS"}) == (GridAxis("nu", -1.0, 1.0),)
    # Any one or two of the gyre's four parameters: their map_axes ranges where the class names them.
    assert map_axes({"system": "gyre"}, ["omega", "A"]) == (GridAxis("omega", 0.3, 4.5), GridAxis("A", 0.05, 0.6))
    assert curve_range(-0.25, 0.25) == (-0.5, 0.5) and curve_range(-2.0, -1.0) == (-2.5, -0.5)
    for names, message in (([], "got none"), (["A", "A"], "two different"), (["A", "omega", "x_target"], "got A"),
                           (["nope"], "'nope' is not a parameter of gyre")):  # fmt: skip
        with pytest.raises(ValueError, match=message):
            map_axes({"name": "gyre", "system": "gyre"}, names)


def test_a_curve_is_one_batched_rollout_whose_cells_stand_alone():
    cfg = {"name": "gyre_param", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1]}
    policy = load_policy(GYRE_RUN)
    values = torch.tensor([0.05, 0.3, 0.6])
    curve = evaluate_grid(cfg, policy, {"A": values}, 3, seed=4, max_steps=30)
    assert curve.batch_size == torch.Size([3]) and curve["returns"].shape == (3, 3)
    torch.testing.assert_close(curve["A"], values.double())
    alone = evaluate_grid(cfg, policy, {"A": values[2:]}, 3, seed=4, max_steps=30)  # omega: the same draws
    torch.testing.assert_close(alone["returns"][0], curve["returns"][2], rtol=1e-5, atol=1e-5)
    assert curve["returns"].std() > 0
    with pytest.raises(ValueError, match="one or two parameters"):
        evaluate_grid(cfg, None, {"A": values, "omega": values, "x_target": values}, 2, seed=0)


@pytest.fixture(scope="module")
def pendulum_m_runs(tmp_path_factory) -> Path:
    """Smoke runs of a one-parameter user env (Pendulum-v1, mass alone), trained through train.py --config-dir."""
    root = tmp_path_factory.mktemp("pendulum_m")
    (root / "conf" / "env").mkdir(parents=True)
    (root / "conf" / "env" / "pendulum_m.yaml").write_text(
        "name: pendulum_m\nsystem: gym\nenv_id: Pendulum-v1\nparameters:\n  m: {range: [0.5, 2.0], attribute: m}\n"
        "max_steps: 200\n"
    )
    for seed in (0, 1):
        done = subprocess.run(
            [sys.executable, "train.py", "--config-dir", str(root / "conf"), "env=pendulum_m", "agent=td3",
             f"seed={seed}", "protocol=smoke", "logger.wandb.mode=disabled", "logger.progress=false",
             f"hydra.run.dir={root / 'runs' / 'td3' / f'seed{seed}'}"],
            capture_output=True, text=True, cwd=ROOT,
        )  # fmt: skip
        assert done.returncode == 0, done.stderr[-2000:]
    return root / "runs"


def test_evaluate_draws_the_curve_of_a_one_parameter_system(pendulum_m_runs, tmp_path):
    out = tmp_path / "curve"
    assert evaluate([str(pendulum_m_runs), "--out", str(out), "--cells", "5", "--episodes-per-cell", "2",
                     "--max-steps", "10"]) == 0  # fmt: skip
    with open(out / "generalization.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == ["env", "agent", "seed", "m", "return_mean", "return_std", "episodes",
                             "in_training_range", "run", "params_source"]  # fmt: skip
    assert len(rows) == 2 * 5 and {(r["agent"], r["seed"]) for r in rows} == {("td3", "0"), ("td3", "1")}
    assert [r["m"] for r in rows[:5]] == ["0.25", "0.875", "1.5", "2.125", "2.75"]
    assert [r["in_training_range"] for r in rows[:5]] == ["False", "True", "True", "False", "False"]
    assert (out / "generalization_pendulum_m.png").stat().st_size > 10_000 and not (out / "maps").exists()


def test_evaluate_takes_any_one_or_two_axes(tmp_path, capsys):
    quick = ["--cells", "2", "--episodes-per-cell", "1", "--max-steps", "3", "--no-rollouts"]
    assert evaluate([str(GYRE_RUN), "--out", str(tmp_path / "omega"), "--axes", "omega", *quick]) == 0
    with open(tmp_path / "omega" / "generalization.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[3:5] == ["omega", "return_mean"] and [r["omega"] for r in rows] == ["0.3", "4.5"]
    for extra, message in ((["--axes", "A", "--axis-2", "0", "1"], "--axis-2: the curve over A has one axis"),
                           (["--axes", "A", "omega", "y_target"], "--axes names one parameter"),
                           (["--axes", "nope"], "--axes: 'nope' is not a parameter")):  # fmt: skip
        capsys.readouterr()
        with pytest.raises(SystemExit):
            evaluate([str(GYRE_RUN), "--out", str(tmp_path / "bad"), *extra, *quick])
        assert message in capsys.readouterr().err
    assert not (tmp_path / "bad").exists()


def test_the_curve_figure_draws_each_seed_the_means_and_their_differences():
    import numpy as np

    from hyperrl.evaluation.plots import generalization_curve_figure

    values = np.linspace(0.25, 2.75, 5)
    curves = {"hyperl (1 seed)": np.zeros((1, 5)), "td3 (2 seeds)": np.ones((2, 5))}
    fig = generalization_curve_figure(curves, ("m", values), (0.5, 2.0), {"hyperl - td3": -np.ones(5)})
    left, right = fig.axes
    assert len(left.get_lines()) == 1 + 1 + 2 + 1 and right.get_ylabel() == "return difference"
    fig.clf()


def test_a_terminating_systems_map_gives_each_cells_reach_rate_and_steps_to_reach(tmp_path):
    cfg = {"name": "gyre_param", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1]}
    grid = evaluate_grid(cfg, load_policy(GYRE_RUN), {"A": torch.tensor([0.1, 0.4])}, 8, seed=2, max_steps=200)
    episodes = grid["returns"].shape[-1]
    assert ((grid["reach_rate"] * episodes).round() == grid["reach_rate"] * episodes).all()  # a share of 8
    reached = grid["reach_rate"] > 0
    assert reached.any() and (grid["steps_to_reach"][reached] < 200).all()
    assert grid["steps_to_reach"][~reached].isnan().all()
    out = tmp_path / "maps"
    assert evaluate([str(GYRE_RUN), "--out", str(out), "--cells", "2", "--episodes-per-cell", "2",
                     "--max-steps", "60", "--no-rollouts"]) == 0  # fmt: skip
    with open(out / "generalization.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[-2:] == ["reach_rate", "steps_to_reach"]
    assert all(0 <= float(r["reach_rate"]) <= 1 for r in rows)
    assert (out / "reach_maps_gyre_param.png").exists()

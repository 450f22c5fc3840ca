"""The evaluation layer: the policy file, re-evaluation of a trained run, grids over mu, and its CLI."""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from omegaconf import OmegaConf
from smoke_config import ROOT, make_cfg
from tensordict import TensorDict

from hyperrl.agents.policy import load_policy, read_policy_record
from hyperrl.evaluation.maps import evaluate_grid
from hyperrl.evaluation.rollouts import evaluate_run
from hyperrl.training.train import train

GYRE_CFG = {"name": "gyre_param", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1]}


@pytest.fixture(scope="module")
def trained(tmp_path_factory) -> dict[str, Path]:
    """Short smoke runs: hyperl on gyre_param, td3 and td3_nomu on ks_param, td3 on gyre_param."""
    runs = {}
    for env, agent in (("gyre_param", "hyperl"), ("gyre_param", "td3"), ("ks_param", "td3_nomu")):
        run_dir = tmp_path_factory.mktemp(f"{env}_{agent}")
        train(make_cfg(f"env={env}", f"agent={agent}"), run_dir)
        runs[f"{env}/{agent}"] = run_dir
    return runs


def _last_eval(run_dir: Path) -> float:
    with open(run_dir / "metrics.csv", newline="") as fh:
        values = [float(r["eval_return_mean"]) for r in csv.DictReader(fh) if r["eval_return_mean"]]
    return values[-1]


@pytest.mark.parametrize("key", ["gyre_param/hyperl", "ks_param/td3_nomu"])
def test_evaluate_run_reproduces_the_last_evaluation(trained, key):
    result = evaluate_run(trained[key])
    expected = _last_eval(trained[key])
    assert result["return_mean"] == pytest.approx(expected, rel=1e-4, abs=1e-6)
    assert len(result["returns"]) == result["episodes"] == 2  # the smoke protocol's eval_episodes
    assert result["return_std"] == pytest.approx(float(torch.tensor(result["returns"]).std(unbiased=False)))


def test_policy_file_loads_in_a_fresh_process_like_the_trained_actor(trained, tmp_path):
    """Bit for bit: the same machine, code and thread count (the fresh process takes this one's).

    torch's default in a fresh process is one thread per core; with two threads MKL splits the hypernetwork's
    GEMMs differently and the actions differ in the last bits (2.8e-9 measured on a 2-core AMD EPYC), so the
    test passed or failed with the core count of the machine and whatever set the threads before.
    """
    run_dir = trained["gyre_param/hyperl"]
    torch.manual_seed(3)
    td = TensorDict({"observation": torch.rand(5, 3), "params": torch.rand(5, 4)}, [5])
    torch.save(td.to_dict(), tmp_path / "inputs.pt")
    script = (
        "import sys, torch; from tensordict import TensorDict; import hyperrl; "
        "torch.set_num_threads(int(sys.argv[4])); torch.set_flush_denormal(True); "
        "td = TensorDict(torch.load(sys.argv[2]), [5]); "
        "torch.save(hyperrl.load_policy(sys.argv[1])(td)['action'], sys.argv[3])"
    )
    args = [str(run_dir), str(tmp_path / "inputs.pt"), str(tmp_path / "a.pt"), str(torch.get_num_threads())]
    subprocess.run([sys.executable, "-c", script, *args], check=True, cwd=ROOT)
    fresh = torch.load(tmp_path / "a.pt")
    # The trained actor, rebuilt from the training checkpoint (the path old run folders take).
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / "checkpoint.pt").write_bytes((run_dir / "checkpoint.pt").read_bytes())
    from_checkpoint = load_policy(tmp_path / "old")(td.clone())["action"]
    torch.testing.assert_close(fresh, from_checkpoint, rtol=0, atol=0)
    assert not torch.allclose(fresh, torch.zeros_like(fresh))


def test_policy_without_params_reads_the_observation_only(trained):
    policy = load_policy(trained["ks_param/td3_nomu"] / "actor.pt")
    assert policy.in_keys == ["observation"]
    assert policy.record["agent"] == "td3_nomu" and policy.record["env"]["name"] == "ks_param"


def test_policy_file_of_another_format_is_refused(tmp_path, trained):
    record = read_policy_record(trained["gyre_param/td3"])
    torch.save({**record, "format": 99}, tmp_path / "actor.pt")
    with pytest.raises(ValueError, match="format 99"):
        load_policy(tmp_path / "actor.pt")


def test_the_random_reference_of_a_map_is_the_same_in_every_process():
    """Random actions come from a stream of the map's seed, not from torch's generator (random per process)."""
    runs = []
    for global_seed in (1, 2):
        torch.manual_seed(global_seed)
        before = torch.get_rng_state()
        runs.append(evaluate_grid(GYRE_CFG, None, _grid(2), 3, seed=7, max_steps=30)["returns"])
        assert torch.equal(torch.get_rng_state(), before)  # the caller's stream is left as it was
    torch.testing.assert_close(runs[0], runs[1], rtol=0, atol=0)


def _grid(cells: int = 3):
    return {"A": torch.linspace(0.05, 0.6, cells), "omega": torch.linspace(0.3, 4.5, cells)}


def test_grid_shape_and_determinism_by_seed(trained):
    policy = load_policy(trained["gyre_param/td3"])
    first = evaluate_grid(GYRE_CFG, policy, _grid(3), 4, seed=7, max_steps=40)
    again = evaluate_grid(GYRE_CFG, policy, _grid(3), 4, seed=7, max_steps=40)
    other = evaluate_grid(GYRE_CFG, policy, _grid(3), 4, seed=8, max_steps=40)
    assert first.batch_size == torch.Size([3, 3]) and first["returns"].shape == (3, 3, 4)
    torch.testing.assert_close(first["returns"], again["returns"], rtol=0, atol=0)
    assert not torch.allclose(first["returns"], other["returns"])
    torch.testing.assert_close(first["A"][:, 0], _grid(3)["A"].double())


def test_grid_gives_every_cell_the_same_targets_and_starts(trained):
    """Common random numbers: episode k of every cell has the same target and start, whatever the policy."""
    from hyperrl.envs import make_env

    env = make_env(GYRE_CFG, batch_size=9 * 4, seed=7)
    params = torch.full((9, 4, 4), math.nan, dtype=torch.float64)
    params[..., 2] = torch.linspace(0.1, 0.5, 9)[:, None]
    starts = env.shared_starts(params)
    assert torch.equal(starts["params"][:, :, :2], starts["params"][:1, :, :2].expand(9, 4, 2))
    assert torch.equal(starts["state"], starts["state"][:1].expand(9, 4, 2))
    assert not torch.equal(starts["state"][0, 0], starts["state"][0, 1])
    torch.testing.assert_close(starts["params"][:, 0, 2], torch.linspace(0.1, 0.5, 9).float())


def test_a_cell_alone_equals_the_same_cell_inside_the_grid(trained):
    policy = load_policy(trained["gyre_param/hyperl"])
    grid = _grid(3)
    full = evaluate_grid(GYRE_CFG, policy, grid, 3, seed=1, max_steps=50)
    alone = evaluate_grid(GYRE_CFG, policy, {"A": grid["A"][2:3], "omega": grid["omega"][1:2]}, 3, seed=1, max_steps=50)
    torch.testing.assert_close(alone["returns"][0, 0], full["returns"][2, 1], rtol=1e-5, atol=1e-5)


def test_ks_cell_alone_equals_the_cell_inside_the_grid(trained):
    policy = load_policy(trained["ks_param/td3_nomu"])
    cfg = {"name": "ks_param", "system": "ks", "nu_range": [-0.25, 0.25], "burn_in": 5.0}
    grid = {"nu": torch.tensor([-0.4, 0.0, 0.3]), "y_ref": torch.tensor([-2.0, 1.0])}
    full = evaluate_grid(cfg, policy, grid, 2, seed=4, max_steps=30)
    alone = evaluate_grid(cfg, policy, {"nu": grid["nu"][2:], "y_ref": grid["y_ref"][1:]}, 2, seed=4, max_steps=30)
    torch.testing.assert_close(alone["returns"][0, 0], full["returns"][2, 1], rtol=1e-5, atol=1e-5)
    assert full["returns"].std() > 0


def test_grid_rejects_unknown_axes_and_empty_grids():
    with pytest.raises(ValueError, match="not a parameter"):
        evaluate_grid(GYRE_CFG, None, {"nu": torch.tensor([0.0]), "omega": torch.tensor([1.0])}, 2, seed=0)
    with pytest.raises(ValueError, match="empty"):
        evaluate_grid(GYRE_CFG, None, {"A": torch.tensor([]), "omega": torch.tensor([1.0])}, 2, seed=0)


# ---------------------------------------------------------------------------- the CLI
def _cli(*args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "hyperrl.evaluate", *args], capture_output=True, text=True, cwd=cwd)


def test_cli_writes_the_csv_flags_the_training_range_and_draws(trained, tmp_path):
    out = tmp_path / "out"
    runs = [str(trained["gyre_param/hyperl"]), str(trained["gyre_param/td3"])]
    done = _cli(*runs, "--out", str(out), "--cells", "3", "--episodes-per-cell", "2", "--max-steps", "60")
    assert done.returncode == 0, done.stderr
    with open(out / "generalization.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:9] == [
        "env", "agent", "seed", "A", "omega", "return_mean", "return_std", "episodes", "in_training_range",
    ]  # fmt: skip
    assert len(rows) == 2 * 9 and {r["agent"] for r in rows} == {"hyperl", "td3"}
    ranges = OmegaConf.load(trained["gyre_param/td3"] / "config.yaml").env
    for row in rows:
        inside = ranges.A_range[0] <= float(row["A"]) <= ranges.A_range[1] and (
            ranges.omega_range[0] <= float(row["omega"]) <= ranges.omega_range[1]
        )
        assert row["in_training_range"] == str(inside)
    assert {r["in_training_range"] for r in rows} == {"True", "False"}
    figures = {p.name for p in out.rglob("*.png")}
    assert {"mean_maps_gyre_param.png", "difference_maps_gyre_param.png", "gyre_trajectories_gyre_param.png"} <= figures
    assert "gyre_param_hyperl_seed0.png" in figures and "costs_gyre_param.png" in figures


@pytest.mark.slow
def test_cli_draws_the_ks_controlled_solution(trained, tmp_path):
    out = tmp_path / "ks"
    done = _cli(str(trained["ks_param/td3_nomu"]), "--out", str(out), "--cells", "2", "--episodes-per-cell", "1",
                "--max-steps", "40")  # fmt: skip
    assert done.returncode == 0, done.stderr
    assert (out / "ks_controlled_ks_param.png").exists()


@pytest.mark.parametrize(
    "case",
    ["no policy", "different envs", "empty grid", "missing folder", "bad episodes",
     pytest.param("negative seed", marks=pytest.mark.slow)],
)  # fmt: skip
def test_cli_bad_input_is_one_line_and_writes_nothing(trained, tmp_path, case):
    out = tmp_path / "out"
    empty = tmp_path / "empty"
    empty.mkdir()
    (empty / "config.yaml").write_text("seed: 0\n")
    args = {
        "no policy": [str(empty)],
        "different envs": [str(trained["gyre_param/td3"]), str(trained["ks_param/td3_nomu"])],
        "empty grid": [str(trained["gyre_param/td3"]), "--cells", "0"],
        "missing folder": [str(tmp_path / "nope")],
        "bad episodes": [str(trained["gyre_param/td3"]), "--episodes-per-cell", "0"],
        "negative seed": [str(trained["gyre_param/td3"]), "--seed", "-1"],
    }[case]
    done = _cli(*args, "--out", str(out))
    assert done.returncode == 2
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: "), done.stderr
    assert not out.exists()


def test_summary_and_policy_file_are_written_by_training(trained):
    run_dir = trained["gyre_param/td3"]
    summary = json.loads((run_dir / "summary.json").read_text())
    record = read_policy_record(run_dir / "actor.pt")
    assert record["episodes"] == summary["episodes"] and record["seed"] == summary["seed"] == 0

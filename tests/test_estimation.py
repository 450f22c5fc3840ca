"""What the policy sees as mu (transforms), the estimators, and the CLIs' bad input."""

from __future__ import annotations

import csv
import subprocess
import sys

import pytest
import torch
from smoke_config import ROOT
from tensordict import TensorDict
from torchrl.envs import TransformedEnv

from hyperrl.envs import make_env
from hyperrl.envs.rollouts import rollout_from
from hyperrl.estimation import (
    EstimatedParams,
    NoisyParams,
    NominalParams,
    SystemIdentification,
    fit_estimator,
)
from hyperrl.estimation.base import window_tensordict
from hyperrl.estimation.learned import simulate_windows
from hyperrl.evaluation.maps import evaluate_grid

OMEGA = [0.6283185307179586, 3.141592653589793]
GYRE = {"name": "gyre_param", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": OMEGA, "max_steps": 40}


def _start(n: int = 6, seed: int = 0):
    env = make_env(GYRE, batch_size=n, seed=seed)
    return env.shared_starts(torch.full((1, n, 4), float("nan"), dtype=torch.float64)).reshape(-1)


def _window_td(data, window: int) -> TensorDict:
    td = window_tensordict(data["observation"], data["action"], data["params"])
    assert td.batch_size[1] == window
    return td


def _fixed_actions(td):
    td["action"] = torch.sin(td["observation"][..., :2] * 7.0)  # depends on the state only, not on params
    return td


@pytest.mark.parametrize("make", [NominalParams, lambda: NoisyParams(0.3, seed=1)])
def test_transform_keeps_true_params_and_task_entries_and_not_the_dynamics(make):
    start = _start()
    bare = rollout_from(make_env(GYRE, batch_size=6, seed=0), _fixed_actions, start)
    seen = rollout_from(TransformedEnv(make_env(GYRE, batch_size=6, seed=0), make()), _fixed_actions, start)
    assert torch.equal(seen["true_params"], bare["params"])  # the truth, kept
    assert torch.equal(seen["params"][..., :2], bare["params"][..., :2])  # the target: task entries untouched
    assert not torch.equal(seen["params"][..., 2:], bare["params"][..., 2:])
    assert torch.equal(seen["next", "observation"], bare["next", "observation"])  # the dynamics: true mu
    assert torch.equal(start["params"], _start()["params"])  # the start is left as it was


def test_noise_is_drawn_once_per_episode_and_reproducibly():
    env = TransformedEnv(make_env({**GYRE, "max_steps": 5}, batch_size=4, seed=0), NoisyParams(0.2, seed=3))
    td = env.rollout(12, _fixed_actions, break_when_any_done=False)  # resets after 5 steps: new noise
    noise = td["params"][..., 2:] - td["true_params"][..., 2:]
    assert torch.allclose(noise[:, :5], noise[:, :1].expand(-1, 5, -1))
    assert not torch.allclose(noise[:, 5], noise[:, 0])
    again = TransformedEnv(make_env({**GYRE, "max_steps": 5}, batch_size=4, seed=0), NoisyParams(0.2, seed=3))
    assert torch.equal(again.rollout(12, _fixed_actions, break_when_any_done=False)["params"], td["params"])


def test_reset_from_a_transformed_output_uses_the_true_params():
    env = TransformedEnv(make_env(GYRE, batch_size=3, seed=0), NominalParams())
    td = env.reset()
    again = env.reset(td.clone())
    assert torch.equal(again["true_params"], td["true_params"])


def test_noisy_zero_equals_true_on_a_grid():
    grid = {"A": torch.tensor([0.1, 0.5]), "omega": torch.tensor([1.0])}
    a = evaluate_grid(GYRE, _fixed_actions, grid, 3, seed=0)
    b = evaluate_grid(GYRE, _fixed_actions, grid, 3, seed=0, transform=NoisyParams(0.0))
    assert torch.equal(a["returns"], b["returns"])


def test_estimated_params_are_nominal_until_the_first_estimate():
    sysid = SystemIdentification(GYRE, iterations=30)
    env = TransformedEnv(make_env(GYRE, batch_size=3, seed=0), EstimatedParams(sysid, window=6, every=3))
    td = rollout_from(env, _fixed_actions, _start(3))
    nominal = torch.tensor([0.25, (0.6283185307179586 + 3.141592653589793) / 2])
    assert torch.allclose(td["params"][:, :6, 2:], nominal.expand(3, 6, 2))
    assert not torch.allclose(td["params"][:, 6, 2:], nominal.expand(3, 2))


def test_sysid_recovers_A_and_omega_on_simulated_gyre_paths():
    # The model is the env's own arithmetic, so the loss is ~0 at the truth; 1e-2 in A (3 % of the range) and
    # 5e-2 in omega (2 %) leave room for Adam's last steps. Windows in the training range, random actions.
    data = simulate_windows(GYRE, 10, 24, seed=5, margin=0.0, windows_per_episode=1)
    td = _window_td(data, 10)
    error = (SystemIdentification(GYRE, iterations=100).estimate(td) - data["params"]).abs()
    assert torch.equal(error[:, :2], torch.zeros_like(error[:, :2]))
    assert (error[:, 2] < 1e-2).float().mean() >= 0.9 and (error[:, 3] < 5e-2).float().mean() >= 0.9


def test_learned_estimator_beats_nominal_on_held_out_episodes(tmp_path):
    # A small budget (about 4 s): the flow is linear in A, so A is learnt first; omega, which enters through
    # sin(omega t) at the episode's absolute time, needs far more data (docs/estimation.md).
    estimator = fit_estimator(GYRE, 8, episodes=512, epochs=20, hidden=(64,), progress=False, seed=0)
    estimator.save(tmp_path / "estimator.pt")
    loaded = type(estimator).load(tmp_path / "estimator.pt")
    data = simulate_windows(GYRE, 8, 128, seed=99, windows_per_episode=1)
    td = _window_td(data, 8)
    learned = (loaded.estimate(td)[:, 2] - data["params"][:, 2]).abs().mean()
    nominal = (0.25 - data["params"][:, 2]).abs().mean()
    assert learned < 0.7 * nominal


def _cli(module: str, *args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", module, *args], capture_output=True, text=True, cwd=ROOT)


# Each case starts a CLI process (about 10 s): one in the default suite, the others with -m slow.
@pytest.mark.parametrize(
    "source",
    ["foo", pytest.param("noisy:-1", marks=pytest.mark.slow), pytest.param("learned:/nope.pt", marks=pytest.mark.slow)],
)
def test_evaluate_bad_params_source_is_one_line(tmp_path, source):
    run = ROOT / "docs/results/cpu-quick/runs/gyre_param/td3/seed0"
    done = _cli("hyperrl.evaluate", str(run), "--out", str(tmp_path / "out"), "--params", source)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert done.stderr.startswith("error: ") and not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "args",
    [["fit", "--env", "nope", "--window", "5"], ["fit", "--env", "gyre_param", "--window", "0"],
     pytest.param(["fit", "--env", "gyre_param", "--window", "100000"], marks=pytest.mark.slow),
     pytest.param(["accuracy", "--env", "gyre_param", "--windows", "5", "--learned", "/nope.pt"],
                  marks=pytest.mark.slow),
     pytest.param(["robustness", "docs/results/cpu-quick/runs/gyre_param/td3/seed0", "--sources", "noisy:-1"],
                  marks=pytest.mark.slow)],
)  # fmt: skip
def test_estimation_cli_bad_input_is_one_line(tmp_path, args):
    done = _cli("hyperrl.estimation", *args, "--out", str(tmp_path / "out"))
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1, done.stderr
    assert done.stderr.startswith("error: ") and not (tmp_path / "out").exists()


RUN = "docs/results/cpu-quick/runs/gyre_param/td3/seed0"
EPISODE = "longer than an episode of gyre_param"


# In-process, each case a fraction of a second: main(argv) exits as the command does (one line, code 2).
@pytest.mark.parametrize(
    ("args", "message"),
    [
        # fit
        (["fit", "--env", "gyre_param", "--window", "100000"],
         f"--window: a window of 100000 steps is {EPISODE} (800 steps, the env's max_steps); give at most 800"),
        (["fit", "--env", "ks_param", "--window", "20", "--max-steps", "10"],
         "--window: a window of 20 steps is longer than an episode of ks_param (10 steps, --max-steps)"),
        (["fit", "--env", "gyre_param", "--window", "0"], "--window must be >= 1, got 0"),
        (["fit", "--env", "gyre_param", "--window", "-5"], "--window must be >= 1, got -5"),
        (["fit", "--env", "gyre_param", "--window", "5", "--episodes", "1"], "--episodes must be >= 2, got 1"),
        (["fit", "--env", "gyre_param", "--window", "5", "--epochs", "-1"], "--epochs must be >= 1, got -1"),
        (["fit", "--env", "gyre_param", "--window", "5", "--hidden", "64", "0"], "--hidden must be >= 1, got 0"),
        (["fit", "--env", "gyre_param", "--window", "5", "--margin", "-0.1"], "--margin must be a finite number >= 0"),
        (["fit", "--env", "gyre_param", "--window", "5", "--margin", "nan"], "--margin must be a finite number >= 0"),
        (["fit", "--env", "gyre_param", "--window", "5", "--policy", "{tmp}/nope"], "cannot load its policy"),
        (["fit", "--env", "gyre_param", "--window", "5", "--policy", "docs/results/cpu-quick/runs/ks_param/td3/seed0"],
         "is a policy of another system"),
        (["fit", "--env", "nope", "--window", "5"], "unknown env 'nope'"),
        (["fit", "--env", "{tmp}/broken.yaml", "--window", "5"], "cannot read it"),
        (["fit", "--env", "gyre_param", "--window", "5", "--seed", "-1"], "--seed must be an integer"),
        (["fit", "--env", "gyre_param", "--window", "5", "--threads", "0"], "--threads must be >= 1, got 0"),
        (["fit", "--env", "gyre_param", "--window", "5", "--max-steps", "0"], "--max-steps must be >= 1, got 0"),
        (["fit", "--env", "gyre_param", "--window", "5", "--out", "{tmp}/a_file"], "is a file, not a folder"),
        (["fit", "--env", "gyre_param", "--window", "five"], "argument --window: invalid int value: 'five'"),
        # accuracy
        (["accuracy", "--env", "gyre_param", "--windows", "5", "100000"],
         f"--windows: a window of 100000 steps is {EPISODE} (800 steps, the env's max_steps)"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "1"], "--windows must be >= 2, got 1"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "--episodes", "0"], "--episodes must be >= 2, got 0"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "--iterations", "-1"], "--iterations must be >= 0"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "--starts", "0"], "--starts must be >= 1, got 0"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "--learned", "{tmp}/nope.pt"], "no estimator file"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "--learned", "{ks_estimator}"],
         "is for system 'ks', the env is of 'gyre'"),
        (["accuracy", "--env", "gyre_param", "--windows", "3", "--learned", "{gyre_estimator}", "--max-steps", "4"],
         f"--learned {{gyre_estimator}}: a window of 5 steps is {EPISODE} (4 steps, --max-steps)"),
        (["accuracy", "--env", "gyre_param", "--windows", "5", "--out", "{tmp}/a_file/out"], "is a file, not a folder"),
        (["accuracy", "--env", "gyre_param", "--windows"], "expected at least one argument"),
        # robustness
        (["robustness", RUN, "--sigmas", "0", "-0.1"], "--sigmas must be finite numbers >= 0, got 0 -0.1"),
        (["robustness", RUN, "--sigmas", "inf"], "--sigmas must be finite numbers >= 0, got inf"),
        (["robustness", RUN, "--episodes", "0"], "--episodes must be >= 1, got 0"),
        (["robustness", RUN, "--window", "1"], "--window must be >= 2, got 1"),
        (["robustness", RUN, "--every", "0"], "--every must be >= 1, got 0"),
        (["robustness", RUN, "--margin", "-1"], "--margin must be a finite number >= 0, got -1"),
        (["robustness", RUN, "--sources", "sysid", "--window", "900"],
         f"--window (sysid): a window of 900 steps is {EPISODE} (800 steps, the env's max_steps)"),
        (["robustness", RUN, "--sources", "sysid", "--max-steps", "10"],
         f"--window (sysid): a window of 20 steps is {EPISODE} (10 steps, --max-steps)"),
        (["robustness", RUN, "--sources", "learned:{gyre_estimator}", "--max-steps", "4"],
         f"--sources learned:{{gyre_estimator}}: a window of 5 steps is {EPISODE} (4 steps, --max-steps)"),
        (["robustness", RUN, "--sources", "learned:{ks_estimator}"], "is for system 'ks'"),
        (["robustness", RUN, "--sources", "noisy:-1"], "noisy:SIGMA needs a finite sigma >= 0"),
        (["robustness", RUN, "docs/results/cpu-quick/runs/ks_param/td3/seed0"], "the runs are of different envs"),
        (["robustness", "{tmp}/damaged"], "cannot load its policy"),
        (["robustness", "{tmp}/broken_config"], "cannot read it"),
        (["robustness", "{tmp}/nope"], "does not exist"),
        (["robustness", RUN, "--out", "{tmp}/a_file"], "is a file, not a folder"),
    ],
)  # fmt: skip
def test_estimation_bad_input_is_one_line_before_any_work(tmp_path, monkeypatch, capsys, args, message):
    import hyperrl.estimation.command as cli
    import hyperrl.estimation.robustness as robustness
    from hyperrl.estimation import LearnedEstimator

    def no_work(*_args, **_kwargs):
        raise AssertionError("the command started its work on bad input")

    for module, name in ((cli, "fit_estimator"), (cli, "simulate_windows"), (robustness, "rollout_from")):
        monkeypatch.setattr(module, name, no_work)
    (tmp_path / "a_file").write_text("x")
    (tmp_path / "broken.yaml").write_text("system: [unclosed\n")
    for name, text in (("damaged", None), ("broken_config", "env: [unclosed\n")):
        (tmp_path / name).mkdir()
        (tmp_path / name / "config.yaml").write_text(text or (ROOT / RUN / "config.yaml").read_text())
        (tmp_path / name / "actor.pt").write_bytes((ROOT / RUN / "actor.pt").read_bytes()[: None if text else 100])
    places = {"tmp": str(tmp_path), "ks_estimator": str(tmp_path / "ks.pt"), "gyre_estimator": str(tmp_path / "g.pt")}
    if "{ks_estimator}" in " ".join(args):
        LearnedEstimator({"name": "ks_param", "system": "ks"}, 5, hidden=(4,)).save(places["ks_estimator"])
    if "{gyre_estimator}" in " ".join(args):
        LearnedEstimator(GYRE, 5, hidden=(4,)).save(places["gyre_estimator"])
    argv = [a.format(**places) for a in args]
    monkeypatch.chdir(ROOT)
    with pytest.raises(SystemExit) as err:
        cli.main(argv + ([] if "--out" in argv else ["--out", str(tmp_path / "out")]))
    lines = capsys.readouterr().err.strip().splitlines()
    assert err.value.code == 2 and len(lines) == 1 and lines[0].startswith("error: "), lines
    assert message.format(**places) in lines[0]
    assert not (tmp_path / "out").exists()


def test_robustness_writes_its_table_and_measures_only_what_it_lacks(tmp_path):
    from hyperrl.estimation.command import RETURNS_FILE, main

    runs = ROOT / "docs/results/cpu-quick/runs/gyre_param"
    common = ["--out", str(tmp_path), "--episodes", "4", "--max-steps", "30", "--sigmas", "0", "0.1"]
    assert main(["robustness", str(runs / "td3/seed0"), *common]) == 0
    lines = (tmp_path / RETURNS_FILE).read_text().splitlines()
    assert len(lines) == 3  # true, noisy:0.1, nominal
    more = ["robustness", str(runs / "td3/seed0"), str(runs / "td3_nomu/seed0"), *common]
    with pytest.raises(SystemExit):  # more runs replace the table of one: asked for with --overwrite
        main(more)
    assert main([*more, "--overwrite"]) == 0
    assert (tmp_path / RETURNS_FILE).read_text().splitlines()[:3] == lines  # kept, not measured again
    assert len((tmp_path / RETURNS_FILE).read_text().splitlines()) == 6
    with open(tmp_path / "robustness.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {(r["agent"], r["params_source"]) for r in rows} == {
        (a, s) for a in ("td3", "td3_nomu") for s in ("true", "noisy:0.1", "nominal")
    }
    assert sum(int(r["episodes"]) for r in rows if r["agent"] == "td3" and r["params_source"] == "true") == 4
    assert (tmp_path / "robustness_gyre_param.png").exists() and (tmp_path / "estimation_error_gyre_param.png").exists()
    with open(tmp_path / RETURNS_FILE, "a") as fh:  # a kill in the middle of a line
        fh.write('{"run": "td3')
    assert main([*more]) == 0  # the same inputs: resumed
    assert len((tmp_path / RETURNS_FILE).read_text().splitlines()) == 6


def test_agent_label_names_precision_and_two_stage_runs():
    from hyperrl.common.run_folder import agent_label

    agent = {"agent": {"name": "hyperl"}}
    assert agent_label(agent) == "hyperl"
    assert agent_label({**agent, "precision": "bf16"}) == "hyperl_bf16"
    assert agent_label({**agent, "params_source": "noisy:0.2"}) == "hyperl_noisy0.2"
    assert agent_label({**agent, "params_source": "learned:/x/estimator.pt"}) == "hyperl_learned"

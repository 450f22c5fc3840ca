"""benchmarks/sb3_peer.py: the project's evaluation episodes, the gymnasium observation, the budget, the CLI."""

from __future__ import annotations

import csv
import importlib.util
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from smoke_config import ROOT, make_cfg
from tensordict.nn import TensorDictModule

from hyperrl.evaluation.rollouts import eval_seed, evaluate
from hyperrl.training.train import build_envs_and_agent, prepare_run

pytest.importorskip("stable_baselines3")

_spec = importlib.util.spec_from_file_location("sb3_peer", ROOT / "benchmarks" / "sb3_peer.py")
peer = importlib.util.module_from_spec(_spec)
sys.modules["sb3_peer"] = peer  # the module's dataclass looks itself up there
_spec.loader.exec_module(peer)


class ZeroModel:
    """SB3's ``predict`` interface, acting 0."""

    def __init__(self, action_dim: int) -> None:
        self.action_dim = action_dim

    def predict(self, z: np.ndarray, deterministic: bool = False) -> tuple[np.ndarray, None]:
        assert deterministic and z.dtype == np.float32
        return np.zeros((z.shape[0], self.action_dim), dtype=np.float32), None


@pytest.mark.parametrize("env_name", ["gyre_param", pytest.param("ks_param", marks=pytest.mark.slow)])
def test_evaluation_is_the_trainers(env_name: str, tmp_path: Path) -> None:
    # The trainer's own evaluation env of seed 3 under the quick protocol, built from the composed Hydra config.
    seed = 3
    run = prepare_run(make_cfg(f"env={env_name}", "protocol=quick", "agent=td3", f"seed={seed}"), tmp_path / "run")
    _, trainer_eval_env, _ = build_envs_and_agent(run)
    eval_env = peer.project_eval_env(peer.env_config(env_name), seed, peer.quick_protocol())
    assert eval_env.batch_size == trainer_eval_env.batch_size == torch.Size([100])

    action_dim = trainer_eval_env.action_dim
    zero = TensorDictModule(
        lambda obs: torch.zeros(*obs.shape[:-1], action_dim), in_keys=["observation"], out_keys=["action"]
    )
    expected = evaluate(trainer_eval_env, zero, run.eval_seed)["return"]
    assert torch.equal(peer.evaluate_model(ZeroModel(action_dim), eval_env, seed), expected)


def test_committed_random_reference() -> None:
    # gyre_param/td3/seed0 of the CPU study: its summary's random-policy return (the gyre is the same on every CPU).
    eval_env = peer.project_eval_env(peer.env_config("gyre_param"), 0, peer.quick_protocol())
    torch.manual_seed(20_000)
    assert float(evaluate(eval_env, None, eval_seed(0))["return"].mean()) == -306.2929382324219


@pytest.mark.parametrize(("env_name", "algo"), [("gyre_param", "td3"), ("ks_param", "sac")])
def test_model_sees_the_gymnasium_observation(env_name: str, algo: str) -> None:
    # An untrained model through the evaluation (batched TorchRL env) and through the gymnasium env it trains on,
    # reset to the same parameters and states: the same returns (to float32 round-off of batched matmuls).
    import gymnasium as gym

    protocol = peer.quick_protocol(max_steps=30)
    env_cfg = peer.env_config(env_name)
    vec_env = peer.make_vec_env(env_name, env_cfg, 1, 30)
    model = peer.build_model(algo, vec_env, 0, protocol, 30, peer.Setting([16, 16], 1e-3))
    eval_env = peer.make_env(env_cfg, batch_size=4, seed=eval_seed(0), max_steps=30)
    returns = peer.evaluate_model(model, eval_env, 0)

    eval_env.set_seed(eval_seed(0))
    starts = eval_env.reset()
    params, states = starts["params"], eval_env.state
    single = gym.make(peer.ENV_IDS[env_name], **peer.gym_env_kwargs(env_cfg, 30))
    gym_returns = []
    for row in range(4):
        obs, _ = single.reset(options={"params": params[row].numpy(), "state": states[row].numpy()})
        total, done = 0.0, False
        while not done:
            action, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = single.step(action)
            total, done = total + reward, terminated or truncated
        gym_returns.append(total)
    np.testing.assert_allclose(returns.numpy(), gym_returns, rtol=1e-4, atol=1e-3)


def test_the_gymnasium_env_is_the_config_env() -> None:
    # The id built with the config's keys steps as the trainer's env of that config: same starts, same transitions.
    import gymnasium as gym

    peer.register_gymnasium_envs()
    for env_name in ("gyre_param", "ks_param"):
        env_cfg = peer.env_config(env_name)
        single = gym.make(peer.ENV_IDS[env_name], **peer.gym_env_kwargs(env_cfg, env_cfg["max_steps"]))
        project = peer.make_env(env_cfg, batch_size=1, seed=7)
        assert single.unwrapped.env.max_steps == project.max_steps == env_cfg["max_steps"]
        obs, _ = single.reset(seed=7)
        td = project.reset()
        action = np.linspace(-1.0, 1.0, project.action_dim, dtype=np.float32)
        for _ in range(5):
            expected = torch.cat((td["observation"], td["params"]), dim=-1)[0].numpy()
            np.testing.assert_allclose(obs, expected, rtol=1e-5, atol=1e-6)
            td["action"] = torch.as_tensor(action)[None]
            td = project.step(td)["next"]
            obs, reward, _, _, _ = single.step(action)
            assert reward == pytest.approx(float(td["reward"]), rel=1e-5, abs=1e-6)


def test_budget_resume_and_table(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "sb3"
    argv = ["--env", "gyre_param", "--algo", "td3", "--setting", "project", "--seeds", "0", "--out", str(out)]
    argv += ["--total-episodes", "20", "--max-steps", "12"]
    assert peer.main(argv) == 0
    with open(out / peer.CSV_NAME, newline="") as fh:
        (row,) = list(csv.DictReader(fh))
    assert row["agent"] == "sb3_td3 (256-256, lr 3e-4)" and row["setting"] == "project" and row["seed"] == "0"
    episodes, frames, updates = int(row["episodes"]), int(row["frames"]), int(row["updates"])
    # Two collections of 10 x 12 frames (the warm-up, then one training collection: 20 episodes at least),
    # 50 updates per episode of the second.
    assert frames == 2 * 10 * 12 and episodes >= 20
    assert updates % 50 == 0 and 500 <= updates <= 50 * (episodes - 10)
    assert row["evaluations"] == "1" and row["final_eval_return"] == row["eval_return"]
    capsys.readouterr()
    assert peer.main(argv) == 0  # resumed: the seed is in the CSV, nothing trains
    printed = capsys.readouterr().out
    assert "skipped" in printed and "| sb3_td3 (256-256, lr 3e-4) | 1 | 3e-4 / 3e-4 |" in printed
    assert "(n < 3: no interval)" in printed
    with open(out / peer.CSV_NAME, newline="") as fh:
        assert len(list(csv.DictReader(fh))) == 1


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--seeds", "-1"], "seeds are >= 0"),
        (["--algo", "ppo"], "invalid choice"),
        (["--total-episodes", "10"], "before its first update"),
        (["--out", "/proc/sb3"], "cannot be created"),
    ],
)
def test_bad_input_is_one_line(args: list[str], message: str, capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        peer.main(["--out", "/tmp/unused-sb3-peer", *args] if "--out" not in args else args)
    assert exit_info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1 and message in err


def test_without_sb3_one_line(monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]) -> None:
    monkeypatch.setitem(sys.modules, "stable_baselines3", None)  # what an import finds where it is not installed
    with pytest.raises(SystemExit) as exit_info:
        peer.main(["--out", "/tmp/unused-sb3-peer"])
    assert exit_info.value.code == 2
    assert capsys.readouterr().err == "error: stable-baselines3 is not installed: pip install -e '.[sb3]'\n"

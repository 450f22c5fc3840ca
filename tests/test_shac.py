"""SHAC through the differentiable transition: its losses against hand-written formulas, its rollout's episode
bookkeeping, and its runs: the trainer's files, exact resume after an interruption, and one-line refusals."""

from __future__ import annotations

import csv
import math
import shlex
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from hydra import compose, initialize_config_dir
from omegaconf import OmegaConf
from tensordict import TensorDict
from tensordict.nn import TensorDictModule
from torch import nn
from torchrl.envs import ExplorationType, set_exploration_type

import hyperrl.training.persistence as persistence
import hyperrl.training.physics_loop as shac_training
from hyperrl.agents.policy import load_policy
from hyperrl.agents.shac import SHACLoss, WindowStart, build_shac_agent, rollout_window
from hyperrl.common.errors import ConfigError
from hyperrl.envs import GyreEnv, KSEnv
from hyperrl.evaluation.rollouts import evaluate_run
from hyperrl.training.persistence import config_differences, recorded_config
from hyperrl.training.train import prepare_run, train
from tests.smoke_config import make_cfg

ROOT = Path(__file__).resolve().parents[1]
TINY = ["agent.hidden=[16,16]", "agent.rollout_envs=4", "agent.window=5", "agent.critic_iterations=2"]


def constant_value(value: float) -> TensorDictModule:
    """A value net that says ``value`` everywhere (a zero-weight linear layer with that bias)."""
    layer = nn.Linear(2, 1)
    nn.init.zeros_(layer.weight)
    nn.init.constant_(layer.bias, value)
    return TensorDictModule(layer, in_keys=["observation"], out_keys=["state_value"])


def window_of(rewards: list[list[float]], done: list[list[bool]], terminated: list[list[bool]]) -> TensorDict:
    r = torch.tensor(rewards)
    n, h = r.shape
    d, t = torch.tensor(done), torch.tensor(terminated)
    alive = torch.ones(n, h, dtype=torch.bool)
    alive[:, 1:] = ~torch.cumsum(d, 1)[:, :-1].bool()
    return TensorDict(
        {
            "observation": torch.zeros(n, h, 2),
            "alive": alive,
            "next": {"observation": torch.zeros(n, h, 2), "reward": r[..., None], "done": d[..., None],
                     "terminated": t[..., None]},
        },
        batch_size=[n, h],
    )  # fmt: skip


def test_the_actor_loss_is_the_discounted_window_return_with_the_bootstrap_cut_at_terminations():
    gamma, v = 0.9, 10.0
    actor = TensorDictModule(nn.Linear(2, 1), in_keys=["observation"], out_keys=["action"])
    loss = SHACLoss(actor, constant_value(v), gamma=gamma)
    window = window_of(
        rewards=[[1.0, 2.0, 3.0], [1.0, 2.0, 3.0], [1.0, 2.0, 3.0]],
        done=[[False, False, False], [False, True, False], [True, False, False]],
        terminated=[[False, False, False], [False, True, False], [False, False, False]],
    )
    # row 0 runs the whole window; row 1 terminates at its second step (no bootstrap, the third reward is
    # another episode's); row 2 is truncated at its first step (bootstrapped there).
    expected = [
        1 + gamma * 2 + gamma**2 * 3 + gamma**3 * v,
        1 + gamma * 2,
        1 + gamma * v,
    ]
    value, _ = loss.actor_loss(window)
    assert value.item() == pytest.approx(-sum(expected) / 3 / 3, rel=1e-6)


def test_the_value_targets_are_td_lambda_of_the_alive_steps_with_the_target_net():
    gamma, lmbda, v = 0.9, 0.5, 4.0
    actor = TensorDictModule(nn.Linear(2, 1), in_keys=["observation"], out_keys=["action"])
    loss = SHACLoss(actor, constant_value(v), gamma=gamma, lmbda=lmbda)
    window = window_of([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]], [[False] * 3, [False, True, False]],
                       [[False] * 3, [False, True, False]])  # fmt: skip
    targets = loss.value_targets(window)["value_target"].squeeze(-1)
    # G_t = r_t + gamma [(1 - lmbda) V + lmbda G_{t+1}], G beyond the window = V; nothing after a termination.
    g2 = 3 + gamma * v
    g1 = 2 + gamma * ((1 - lmbda) * v + lmbda * g2)
    g0 = 1 + gamma * ((1 - lmbda) * v + lmbda * g1)
    h1 = 2.0
    h0 = 1 + gamma * ((1 - lmbda) * v + lmbda * h1)
    torch.testing.assert_close(targets, torch.tensor([g0, g1, g2, h0, h1]))


def test_a_row_stops_at_its_goal_and_the_gradient_reaches_the_actor_through_the_physics():
    env = GyreEnv(batch_size=[6], seed=3, goal_tolerance=0.3, max_steps=40)  # a wide goal: some rows end early
    agent = build_shac_agent("shac", env, {"hidden": [8, 8]})
    td = env.reset()
    start = WindowStart(env.state, torch.zeros(6, dtype=torch.long), td["params"])
    window = rollout_window(env, agent.actor, start, 30)
    alive, done = window["alive"], window["next", "done"].squeeze(-1)
    assert done[alive].any() and not alive.all()
    first_end = done.int().argmax(1)
    for row in torch.nonzero(done.any(1)).flatten():  # alive up to and including the step that ends the episode
        assert alive[row, : first_end[row] + 1].all() and not alive[row, first_end[row] + 1 :].any()
    loss, _ = agent.loss.actor_loss(window)
    loss.backward()
    grads = [p.grad for p in agent.actor.parameters()]
    assert all(g is not None and torch.isfinite(g).all() for g in grads) and any(g.abs().max() > 0 for g in grads)


def test_a_diverging_ks_row_is_truncated_at_its_last_finite_state():
    env = KSEnv(nu_range=(-0.25, 0.25), batch_size=[2], seed=0, max_steps=10, burn_in=1.0)
    td = env.reset()
    state = env.state.clone()
    x = 22.0 * torch.arange(64) / 64
    state[1] = 1e4 * (torch.cos(2 * math.pi * x / 22) + torch.sin(4 * math.pi * x / 22))
    agent = build_shac_agent("shac", env, {"hidden": [8, 8]})
    window = rollout_window(env, agent.actor, WindowStart(state, torch.zeros(2, dtype=torch.long), td["params"]), 3)
    assert window["next", "truncated"][1, 0].item() and not window["alive"][1, 1:].any()
    assert torch.equal(window["next", "state"][1, 0], state[1])
    assert torch.isfinite(window["next", "state"]).all()


def test_the_target_net_keeps_target_keep_of_itself_as_shacs_target_critic_alpha():
    env = GyreEnv(batch_size=[2], seed=0)
    agent = build_shac_agent("shac", env, {"hidden": [8, 8]})  # SHAC's default, target_keep 0.2
    target, value = agent.loss.target_value_network_params, agent.loss.value_network_params
    target.apply(lambda t: t.data.fill_(1.0))
    value.apply(lambda t: t.data.fill_(6.0))
    agent.target_updater.step()  # NVlabs/DiffRL: target = alpha * target + (1 - alpha) * critic, alpha = 0.2
    assert all(torch.allclose(t, torch.full_like(t, 0.2 * 1.0 + 0.8 * 6.0)) for t in target.values(True, True))


def test_a_shac_agent_refuses_tau_which_would_read_its_target_rate_the_other_way(tmp_path):
    with pytest.raises(ConfigError, match=r"agent.tau is the TD3 and SAC target rate; .* agent.target_keep .*=0.2$"):
        train(make_cfg("agent=shac", "agent.tau=0.2"), tmp_path / "run")
    assert not (tmp_path / "run").exists()


def test_the_window_is_the_systems_own_unless_the_config_names_one():
    ks = KSEnv(nu_range=(-0.25, 0.25), batch_size=[2], seed=0, burn_in=1.0)
    gyre = GyreEnv(batch_size=[2], seed=0)
    assert build_shac_agent("hyperl_shac", ks, {"hidden": [8], "embedding": [4, 4, 4]}).config.window == 128
    assert build_shac_agent("shac", gyre, {"hidden": [8, 8]}).config.window == 16
    assert build_shac_agent("shac", ks, {"hidden": [8, 8], "window": 8}).config.window == 8


def _rows(run_dir: Path) -> list[dict[str, str]]:
    """``metrics.csv`` without its wall-clock column."""
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


def test_a_shac_run_writes_the_trainer_files_and_its_policy_evaluates_unchanged(tmp_path):
    cfg = make_cfg("agent=hyperl_shac", *TINY[1:], "agent.hidden=[16]")
    summary = train(cfg, tmp_path)
    assert summary["episodes"] >= 6 and summary["updates"] > 0
    assert {p.name for p in tmp_path.iterdir()} >= {"config.yaml", "metrics.csv", "actor.pt", "summary.json"}
    rows = _rows(tmp_path)
    assert len(rows) == summary["episodes"] and all(0 < int(r["length"]) <= 12 for r in rows)
    assert int(rows[-1]["frames"]) <= summary["frames"] and summary["frames"] >= sum(int(r["length"]) for r in rows)
    policy = load_policy(tmp_path / "actor.pt")
    assert policy.record["agent"] == "hyperl_shac"
    assert evaluate_run(tmp_path)["return_mean"] == pytest.approx(summary["final_eval_return"], rel=1e-6)


def test_an_interrupted_shac_run_resumes_to_the_same_run(tmp_path, monkeypatch):
    cfg = make_cfg("agent=shac", *TINY, "protocol.total_episodes=20", "protocol.checkpoint_every=1")
    reference = train(cfg, tmp_path / "whole")
    real_fit, calls = shac_training.fit_value, {"n": 0}

    def fit_then_die(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 9:  # after the checkpoints of the first windows, before the run ends
            raise KeyboardInterrupt
        return real_fit(*args, **kwargs)

    monkeypatch.setattr(shac_training, "fit_value", fit_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "cut")
    assert (tmp_path / "cut" / "checkpoint.pt").exists() and not (tmp_path / "cut" / "summary.json").exists()
    monkeypatch.setattr(shac_training, "fit_value", real_fit)
    resumed = train(cfg, tmp_path / "cut")
    assert _rows(tmp_path / "cut") == _rows(tmp_path / "whole")
    for key in ("episodes", "frames", "updates", "evaluations", "random_return"):
        assert resumed[key] == reference[key]
    whole, cut = (load_policy(tmp_path / d / "actor.pt").state_dict() for d in ("whole", "cut"))
    assert all(torch.equal(whole[k], cut[k]) for k in whole)


@pytest.mark.parametrize(("env", "window"), [("gyre_param", 16), ("ks_param", 128)])
def test_a_smoke_run_of_a_shac_agent_takes_three_actor_steps_with_its_systems_window(tmp_path, env, window):
    summary = train(make_cfg("agent=shac", f"env={env}"), tmp_path)
    assert summary["episodes"] == 6 and summary["updates"] >= 3  # 2 rows: 2 episodes a window, not 64 in one
    assert [int(r["updates"]) for r in _rows(tmp_path)] == [1, 1, 2, 2, 3, 3]
    recorded = OmegaConf.load(tmp_path / "config.yaml").agent  # the number, not null: the run's files say it
    assert (recorded.window, recorded.target_keep) == (window, 0.2)
    assert load_policy(tmp_path).record["agent_config"]["window"] == window


def test_a_shac_smoke_run_killed_after_a_checkpoint_resumes_to_the_uninterrupted_run(tmp_path, monkeypatch):
    cfg = make_cfg("agent=hyperl_shac")
    train(cfg, tmp_path / "whole")
    real_save, saves = persistence.save_atomically, {"n": 0}

    def save_then_die(obj, path):
        real_save(obj, path)
        saves["n"] += 1
        if saves["n"] == 2:  # the second window's checkpoint: 4 of the 6 episodes are in metrics.csv
            raise KeyboardInterrupt

    monkeypatch.setattr(persistence, "save_atomically", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "cut")
    assert len(_rows(tmp_path / "cut")) == 4 and not (tmp_path / "cut" / "summary.json").exists()
    monkeypatch.setattr(persistence, "save_atomically", real_save)
    assert train(make_cfg("agent=hyperl_shac", "resume=true"), tmp_path / "cut")["updates"] == 3
    assert _rows(tmp_path / "cut") == _rows(tmp_path / "whole")


def test_a_system_without_a_transition_and_a_two_stage_source_are_refused_before_any_work(tmp_path):
    cfg = make_cfg("agent=shac", *TINY, "env=pendulum_param")
    with pytest.raises(ConfigError, match="^pendulum_param has no differentiable transition; shac needs one$"):
        train(cfg, tmp_path / "gym")
    with pytest.raises(ConfigError, match="shac trains on the true mu"):
        train(make_cfg("agent=shac", *TINY, "params_source=nominal"), tmp_path / "nominal")
    assert not (tmp_path / "gym").exists() and not (tmp_path / "nominal").exists()


def test_train_py_prints_one_line_for_a_system_without_a_transition(tmp_path):
    done = subprocess.run(
        [sys.executable, "train.py", "env=pendulum_param", "agent=shac", "logger.wandb.mode=disabled",
         f"hydra.run.dir={tmp_path / 'run'}"],
        cwd=ROOT, capture_output=True, text=True, timeout=120,
    )  # fmt: skip
    assert done.returncode == 2
    expected = "error: pendulum_param has no differentiable transition; shac needs one"
    assert done.stderr.strip().splitlines() == [expected]


STUDY = ROOT / "docs" / "results" / "cpu-quick" / "shac"


def study_overrides(env: str, stage: str = "study") -> list[str]:
    """The overrides of ``run.sh``'s ``stage`` for ``env``, without the sweep's values (``seed=0,1,2``) and the
    folder it writes to (``hydra.sweep.dir``)."""
    script = (STUDY / "run.sh").read_text()
    variable = {"gyre_param": "GYRE", "ks_param": "KS", "reaction_diffusion": "EXAMPLE"}[env]
    line = next(line for line in script.splitlines() if line.startswith(f"{variable}="))
    stage_line = next(line for line in script.splitlines() if line.strip().startswith(f"{stage})"))
    (value,) = shlex.split(line.split("=", 1)[1])  # NAME="words": the words
    words = value.split() + shlex.split(stage_line)[2:-1]  # and the stage's, after "study) every_system"
    overrides = ["+study=shac"] + [w for w in words if "=" in w and not w.startswith(("seed=", "hydra."))]
    if env == "reaction_diffusion":  # the example's configs (run.sh's --config-dir): the same search path
        overrides.append(f"hydra.searchpath=[file://{ROOT / 'examples' / 'reaction_diffusion' / 'conf'}]")
    return overrides


@pytest.mark.skipif(not (STUDY / "runs").is_dir(), reason="no committed SHAC study")
def test_the_committed_shac_runs_keep_their_windows_under_the_systems_default(monkeypatch):
    """``window: null`` resolves to the number those runs recorded (16, or 128 on KS): no run differs by its window.

    The one key that may differ is ``agent.tau``: the study's runs were made with SoftUpdate(tau=0.2), i.e.
    keeping 0.8 of the target, before ``target_keep`` replaced it. ``run.sh``'s study stage names that rate,
    ``agent.target_keep=0.8``; the old key is the difference ``resume=auto`` names.
    """
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "reaction_diffusion"))
    folders = sorted((STUDY / "runs").glob("*/*/seed*"))
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for folder in folders:
            env, agent, seed = folder.parts[-3], folder.parts[-2], folder.name.removeprefix("seed")
            cfg = compose("config", overrides=[*study_overrides(env), f"agent={agent}", f"seed={seed}"])
            current = prepare_run(cfg, folder.parent / "not-a-run").config
            differences = config_differences(recorded_config(folder), current)
            assert all(d.startswith("agent.tau: 0.2 in the run, 0.005 now") for d in differences), (folder, differences)


@pytest.mark.skipif(not (STUDY / "rerun" / "runs").is_dir(), reason="no committed SHAC rerun")
def test_the_committed_shac_reruns_are_what_agent_alone_gives_on_each_system(monkeypatch):
    """``run.sh rerun`` names no agent key: each of its runs is, key for key, ``agent=<agent>`` on its system now,
    the window (KS's 128) from the system and the target rate from the agent's defaults."""
    monkeypatch.syspath_prepend(str(ROOT / "examples" / "reaction_diffusion"))
    folders = sorted((STUDY / "rerun" / "runs").glob("*/*/seed*"))
    assert {f.parts[-3] for f in folders} == {"gyre_param", "ks_param", "reaction_diffusion"}
    with initialize_config_dir(config_dir=str(ROOT / "conf"), version_base="1.3"):
        for folder in folders:
            env, agent, seed = folder.parts[-3], folder.parts[-2], folder.name.removeprefix("seed")
            cfg = compose("config", overrides=[*study_overrides(env, "rerun"), f"agent={agent}", f"seed={seed}"])
            current = prepare_run(cfg, folder.parent / "not-a-run").config
            assert config_differences(recorded_config(folder), current) == [], folder
            assert current["agent"]["window"] == (128 if env == "ks_param" else 16)


def test_a_stochastic_actor_samples_in_the_windows_its_scale_learns_and_its_policy_file_acts_by_tanh_loc(tmp_path):
    env = GyreEnv(batch_size=[4], seed=0)
    td = env.reset()
    agent = build_shac_agent("shac", env, {"hidden": [8, 8], "stochastic_actor": True})
    start = WindowStart(env.state.clone(), torch.zeros(4, dtype=torch.long), td["params"])
    with set_exploration_type(ExplorationType.RANDOM):
        first, second = (rollout_window(env, agent.window_actor, start, 3) for _ in range(2))
    assert not torch.equal(first["action"], second["action"])  # sampled
    loss, _ = agent.loss.actor_loss(first)
    loss.backward()
    last = [m for m in agent.window_actor.modules() if isinstance(m, nn.Linear)][-1]  # [loc, scale] pre-activations
    scale_rows = last.weight.grad[env.action_dim :]
    assert torch.isfinite(scale_rows).all() and scale_rows.abs().sum() > 0  # the return's gradient reaches the scale
    summary = train(make_cfg("agent=shac", "agent.stochastic_actor=true", *TINY[1:]), tmp_path)
    policy = load_policy(tmp_path / "actor.pt")
    out = policy(env.reset().select("observation", "params"))
    torch.testing.assert_close(out["action"], torch.tanh(out["loc"]))
    assert evaluate_run(tmp_path)["return_mean"] == pytest.approx(summary["final_eval_return"], rel=1e-6)
    with pytest.raises(ConfigError, match="agent.stochastic_actor is SHAC's option"):
        train(make_cfg("agent=td3", "agent.stochastic_actor=true"), tmp_path / "td3")

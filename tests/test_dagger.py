"""DAgger of the library's MPC: the schedule and the mixture, the teacher's labels, the regression, and its runs (the
trainer's files, exact resume after an interruption mid-collection, one-line refusals, a plug-in system)."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict

from hyperrl.agents import AGENTS
from hyperrl.agents.dagger import TEACHER_ACTION, build_dagger_agent, mix, mixture_weight
from hyperrl.agents.policy import load_policy
from hyperrl.common.errors import ConfigError
from hyperrl.control.core import default_mpc
from hyperrl.control.planners import plan
from hyperrl.envs import GyreEnv, resolve_system
from hyperrl.evaluation.rollouts import evaluate_run
from hyperrl.training.collection import make_replay_buffer
from hyperrl.training.imitation_loop import MPCTeacher, collect
from hyperrl.training.train import train
from tests.smoke_config import make_cfg

ROOT = Path(__file__).resolve().parents[1]
PLUGIN = ROOT / "examples" / "reaction_diffusion"
QUIET = ["protocol=smoke", "logger.wandb.mode=disabled", "logger.progress=false", "device=cpu"]
RUN_FILES = {"config.yaml", "metrics.csv", "checkpoint.pt", "actor.pt", "summary.json"}


def _rows(run_dir: Path) -> list[dict[str, str]]:
    """``metrics.csv`` without its wall-clock column."""
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


def _in_episode(rollout: TensorDict) -> torch.Tensor:
    done = rollout["next", "done"].squeeze(-1).int()
    return (torch.cumsum(done, -1) - done) == 0


def _cli(*args: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(ROOT / "train.py"), *args], cwd=ROOT, capture_output=True, text=True, timeout=300,
        env={**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", **(env or {})},
    )  # fmt: skip


# ---------------------------------------------------------------------------- the pieces
def test_the_schedule_starts_with_the_teacher_and_a_coin_per_row_mixes():
    assert [mixture_weight(0.5, i) for i in (1, 2, 3, 4)] == [1.0, 0.5, 0.25, 0.125]
    assert [mixture_weight(0.0, i) for i in (1, 2, 3)] == [1.0, 0.0, 0.0]  # Ross et al.'s beta_i = 1[i = 1]
    teacher, learner, g = torch.ones(256, 2), -torch.ones(256, 2), torch.Generator().manual_seed(0)
    assert torch.equal(mix(teacher, learner, 1.0, g), teacher) and torch.equal(mix(teacher, learner, 0.0, g), learner)
    mixed = mix(teacher, learner, 0.25, g)
    assert (mixed[:, 0] == mixed[:, 1]).all()  # a coin per row, not per coordinate
    assert 0.15 < (mixed[:, 0] > 0).float().mean() < 0.35


def test_the_first_iteration_acts_with_the_teacher_and_every_visited_state_is_labelled_by_the_planner():
    env, twin = (GyreEnv(batch_size=[4], seed=3, max_steps=10, goal_tolerance=0.05) for _ in range(2))
    config = replace(AGENTS["dagger"], hidden=(8, 8), teacher_iterations=1)
    actor = build_dagger_agent("dagger", env, config).actor
    teacher = MPCTeacher.for_env(env, config, torch.Generator().manual_seed(0))
    assert teacher.settings.replan_every == 5 and teacher.settings.candidates == 1024  # the gyre's MPC
    start = teacher.generator.get_state()
    rollout = collect(env, actor, teacher, beta=mixture_weight(config.beta_decay, 1))
    alive = _in_episode(rollout)
    assert rollout.shape == (4, 10) and teacher.labels == int(alive.sum())
    assert teacher.plans == int(alive[:, [0, 5]].sum())  # planned on the MPC's schedule, steps 0 and 5
    assert torch.equal(rollout["action"][alive], rollout[TEACHER_ACTION][alive])
    # The first labels are the planner's first actions at the start state, from the zero warm start (as mpc's):
    # the plan's first five, one per step, until the next plan.
    td = twin.reset()
    first = plan(teacher.model, twin.state, 0, torch.zeros(4, 10, 2), td["params"], teacher.settings,
                 torch.Generator().set_state(start))  # fmt: skip
    early = alive[:, :5]
    torch.testing.assert_close(rollout[TEACHER_ACTION][:, :5][early], first[:, :5][early], rtol=0, atol=0)
    every_step = MPCTeacher.for_env(env, replace(config, teacher_replan_every=1), torch.Generator().manual_seed(0))
    collect(env, actor, every_step, beta=1.0)
    assert every_step.settings.replan_every == 1 and every_step.plans == every_step.labels
    # With beta = 0 the env steps with the learner's actions; the teacher still labels every state it visits.
    rollout = collect(env, actor, teacher, beta=0.0)
    alive = _in_episode(rollout)
    with torch.no_grad():
        learner = actor(rollout.select("observation", "params"))["action"]
    torch.testing.assert_close(rollout["action"][alive], learner[alive])
    assert not torch.equal(rollout["action"][alive], rollout[TEACHER_ACTION][alive])


@pytest.mark.parametrize("name", ["dagger", "hyperl_dagger"])
def test_the_regression_loss_decreases_on_a_fixed_buffer(name):
    torch.manual_seed(0)
    env = GyreEnv(batch_size=[2], seed=0)
    small = {"hidden": [32], "embedding": [16, 16, 16]} if name == "hyperl_dagger" else {"hidden": [32, 32]}
    agent = build_dagger_agent(name, env, small)
    observation, params = torch.rand(512, 3), torch.rand(512, 4)
    labels = torch.tanh(2 * observation[:, :2] - params[:, 2:])  # a smooth function of z, inside the action box
    buffer = make_replay_buffer(1000, 64, torch.device("cpu"))
    buffer.extend(TensorDict({"observation": observation, "params": params, TEACHER_ACTION: labels}, [512]))
    (optimizer,) = agent.optimizers()
    losses = torch.stack([agent.update(optimizer, buffer.sample()) for _ in range(200)])
    assert losses[-20:].mean() < 0.3 * losses[:20].mean()
    whole = TensorDict({"observation": observation, "params": params, TEACHER_ACTION: labels}, [512])
    assert agent.loss(whole)["loss_actor"] < losses[:20].mean()  # on the whole data set, not just the batches


# ---------------------------------------------------------------------------- runs
@pytest.mark.parametrize(("agent", "env"), [("dagger", "gyre_param"), ("hyperl_dagger", "gyre_param"),
                                            pytest.param("dagger", "ks_param", marks=pytest.mark.slow),
                                            ("hyperl_dagger", "ks_param")])  # fmt: skip
def test_a_smoke_run_writes_every_file_and_its_policy_evaluates_unchanged(tmp_path, agent, env):
    summary = train(make_cfg(f"env={env}", f"agent={agent}"), tmp_path)
    assert {p.name for p in tmp_path.iterdir()} >= RUN_FILES
    rows = _rows(tmp_path)
    assert len(rows) == summary["episodes"] == 6 and all(0 < int(r["length"]) <= 12 for r in rows)
    assert int(rows[-1]["frames"]) == summary["frames"] == sum(int(r["length"]) for r in rows)
    assert summary["updates"] > 0 and rows[-1]["actor_loss"] != "" and all(r["critic_loss"] == "" for r in rows)
    # Every state of every episode was labelled once, and what that cost is on record.
    assert summary["teacher_labels"] == summary["frames"] and summary["teacher_cpu_seconds"] > 0
    # On the system's MPC schedule (every 5 steps for the gyre and the KS): fewer plans than labels.
    replan_every = default_mpc(resolve_system(env.removesuffix("_param"))).replan_every
    settings = summary["teacher_settings"]
    assert settings["replan_every"] == replan_every and settings["iterations"] == 2
    assert 0 < summary["teacher_plans"] <= summary["teacher_labels"] and (replan_every > 1) == (
        summary["teacher_plans"] < summary["teacher_labels"]
    )
    assert json.loads((tmp_path / "summary.json").read_text())["teacher_labels"] == summary["teacher_labels"]
    policy = load_policy(tmp_path)
    assert policy.record["agent"] == agent and policy.record["agent_config"]["algorithm"] == "dagger"
    assert evaluate_run(tmp_path)["return_mean"] == pytest.approx(summary["final_eval_return"], rel=1e-5)


@pytest.mark.parametrize(
    ("agent", "env"), [("dagger", "gyre_param"), pytest.param("hyperl_dagger", "ks_param", marks=pytest.mark.slow)]
)
def test_a_run_interrupted_mid_collection_resumes_to_the_same_run(tmp_path, monkeypatch, agent, env):
    longer = "protocol.total_episodes=8"  # 4 iterations of 2 episodes
    cfg = make_cfg(f"env={env}", f"agent={agent}", longer)
    reference = train(cfg, tmp_path / "whole")
    real_label, calls = MPCTeacher.label, {"n": 0}

    def label_then_die(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 2 * 12 + 5:  # mid-collection of iteration 3: 2 checkpoints, updates and beta < 1 behind
            raise KeyboardInterrupt
        return real_label(self, *args, **kwargs)

    monkeypatch.setattr(MPCTeacher, "label", label_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "cut")
    cut = tmp_path / "cut"
    assert torch.load(cut / "checkpoint.pt", weights_only=True)["progress"]["iteration"] == 2
    assert not (cut / "summary.json").exists() and 0 < int(_rows(cut)[-1]["updates"])
    monkeypatch.setattr(MPCTeacher, "label", real_label)
    resumed = train(make_cfg(f"env={env}", f"agent={agent}", longer, "resume=true"), cut)
    assert _rows(cut) == _rows(tmp_path / "whole")
    for key in ("episodes", "frames", "updates", "evaluations", "random_return", "teacher_labels"):
        assert resumed[key] == reference[key], key
    whole, again = (load_policy(tmp_path / d).state_dict() for d in ("whole", "cut"))
    assert all(torch.equal(whole[k], again[k]) for k in whole)


def test_a_system_without_a_transition_and_a_two_stage_source_are_refused_before_any_work(tmp_path):
    with pytest.raises(ConfigError, match="^pendulum_param has no transition; dagger needs one$"):
        train(make_cfg("agent=dagger", "env=pendulum_param"), tmp_path / "gym")
    with pytest.raises(ConfigError, match="^params_source=nominal: dagger trains on the true mu$"):
        train(make_cfg("agent=hyperl_dagger", "params_source=nominal"), tmp_path / "nominal")
    assert not (tmp_path / "gym").exists() and not (tmp_path / "nominal").exists()
    done = _cli("env=pendulum_param", "agent=dagger", *QUIET, f"hydra.run.dir={tmp_path / 'cli'}")
    assert done.returncode == 2 and not (tmp_path / "cli").exists()
    assert done.stderr.strip().splitlines() == ["error: pendulum_param has no transition; dagger needs one"]


def test_the_plugin_system_trains_a_dagger_agent_through_its_transition(tmp_path):
    run_dir = tmp_path / "rd" / "dagger"
    path = os.pathsep.join([str(ROOT), str(PLUGIN), os.environ.get("PYTHONPATH", "")])
    done = _cli("--config-dir", str(PLUGIN / "conf"), "env=reaction_diffusion", "agent=dagger", *QUIET,
                f"hydra.run.dir={run_dir}", env={"PYTHONPATH": path})  # fmt: skip
    assert done.returncode == 0, done.stderr[-2000:]
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["episodes"] == 6 and summary["teacher_labels"] == summary["frames"] > 0
    assert summary["teacher_settings"]["candidates"] == 0  # the generic model: gradient MPC through the transition
    assert {p.name for p in run_dir.iterdir()} >= RUN_FILES

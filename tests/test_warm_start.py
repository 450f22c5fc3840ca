"""Fine-tuning: a run whose actor starts from another run's ``actor.pt`` (``init_actor``), checked on real TorchRL
losses (TD3's delayed actor), through the trainer (the actor it builds, resume, the folder's config) and its refusals.
"""

from __future__ import annotations

import csv
import shutil

import pytest
import torch

from hyperrl.agents import AGENTS, build_actor, build_agent
from hyperrl.agents.policy import load_policy, policy_record, save_policy, warm_start
from hyperrl.agents.shac import build_shac_agent
from hyperrl.common.errors import ConfigError
from hyperrl.envs import GyreEnv
from hyperrl.training import persistence
from hyperrl.training.train import build_envs_and_agent, prepare_run, train
from tests.smoke_config import make_cfg

GYRE_CFG = {"name": "gyre_param", "system": "gyre"}


def _saved_actor(tmp_path, agent: str, seed: int = 7) -> tuple[str, dict[str, torch.Tensor]]:
    torch.manual_seed(seed)
    env = GyreEnv(batch_size=[1], seed=0)
    actor = build_actor(AGENTS[agent], env.obs_dim, env.params_dim, env.action_dim)
    folder = tmp_path / f"{agent}_source"
    folder.mkdir()
    dims = (env.obs_dim, env.params_dim, env.action_dim)
    save_policy(policy_record(agent, AGENTS[agent], actor, dims, GYRE_CFG, seed=seed), folder / "actor.pt")
    return str(folder), actor.state_dict()


def _rows(run_dir) -> list[dict[str, str]]:
    """``metrics.csv`` without its wall-clock column."""
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


def _same(a: dict[str, torch.Tensor], b: dict[str, torch.Tensor]) -> bool:
    return a.keys() == b.keys() and all(torch.equal(a[k], b[k]) for k in a)


def test_a_td3_agent_started_from_a_dagger_actor_acts_and_targets_with_its_weights(tmp_path):
    source, weights = _saved_actor(tmp_path, "dagger")
    env = GyreEnv(batch_size=[4], seed=0)
    agent = build_agent("td3", env)
    assert not _same(agent.actor.state_dict(), weights)
    warm_start(agent, source)
    assert _same(agent.actor.state_dict(), weights)
    trained = agent.loss.actor_network_params.flatten_keys()  # what the optimiser steps
    delayed = agent.loss.target_actor_network_params.flatten_keys()  # TD3's target policy
    assert all(torch.equal(trained[k], delayed[k]) for k in trained.keys())
    td = env.reset()
    assert torch.equal(agent.actor(td.clone())["action"], load_policy(source)(td.clone())["action"])


def test_a_policy_of_another_architecture_is_refused_naming_what_does_not_fit(tmp_path):
    source, _ = _saved_actor(tmp_path, "hyperl_dagger")
    agent = build_shac_agent("shac", GyreEnv(batch_size=[2], seed=0))
    before = {k: v.clone() for k, v in agent.actor.state_dict().items()}
    with pytest.raises(ValueError, match="holds a hyperl_dagger actor .* shac's"):
        warm_start(agent, source)
    narrow = build_shac_agent("shac", GyreEnv(batch_size=[2], seed=0), {"hidden": [64, 64]})
    mlp_source, _ = _saved_actor(tmp_path, "dagger")
    with pytest.raises(
        ValueError, match=r"dagger actor whose module\.net\.0\.weight is \(256, 7\), shac's is \(64, 7\)"
    ):
        warm_start(narrow, mlp_source)
    assert _same(agent.actor.state_dict(), before)


def test_the_trainer_starts_a_fresh_shac_run_from_init_actor_and_records_it(tmp_path):
    source, weights = _saved_actor(tmp_path, "dagger")
    cfg = make_cfg("agent=shac", f"init_actor={source}")
    env, _, agent = build_envs_and_agent(prepare_run(cfg, tmp_path / "run"))
    assert _same(agent.actor.state_dict(), weights)
    summary = train(cfg, tmp_path / "run")
    assert summary["episodes"] > 0
    assert f"init_actor: {source}" in (tmp_path / "run" / "config.yaml").read_text()
    with pytest.raises(ConfigError, match="another configuration .*init_actor"):
        train(make_cfg("agent=shac"), tmp_path / "run")  # the same folder from random weights is another run


def test_a_fine_tuning_run_killed_after_a_checkpoint_resumes_exactly_without_its_source(tmp_path, monkeypatch):
    source, _ = _saved_actor(tmp_path, "dagger")
    cfg = make_cfg("agent=shac", f"init_actor={source}")
    train(cfg, tmp_path / "whole")
    real_save, saves = persistence.save_atomically, {"n": 0}

    def save_then_die(obj, path):
        real_save(obj, path)
        saves["n"] += 1
        if saves["n"] == 2:  # the second window's checkpoint
            raise KeyboardInterrupt

    monkeypatch.setattr(persistence, "save_atomically", save_then_die)
    with pytest.raises(KeyboardInterrupt):
        train(cfg, tmp_path / "cut")
    monkeypatch.setattr(persistence, "save_atomically", real_save)
    shutil.rmtree(source)  # the checkpoint holds the actor now
    train(cfg, tmp_path / "cut")
    assert _rows(tmp_path / "cut") == _rows(tmp_path / "whole")
    whole, cut = (load_policy(tmp_path / d).state_dict() for d in ("whole", "cut"))
    assert _same(whole, cut)


@pytest.mark.parametrize(
    ("value", "message"),
    [
        ("{missing}", r"^init_actor=.*missing: no such file or folder$"),
        ("{empty_folder}", r"^init_actor: .* holds no actor\.pt and no checkpoint\.pt$"),
        (
            "{hyper}",
            r"^init_actor: .* holds a hyperl_dagger actor without module\.net\.0\.weight: it does not fit shac's$",
        ),
    ],
)
def test_a_bad_init_actor_is_one_line_before_any_work(tmp_path, value, message):
    (tmp_path / "empty").mkdir()
    hyper, _ = _saved_actor(tmp_path, "hyperl_dagger")
    path = value.format(missing=tmp_path / "missing", empty_folder=tmp_path / "empty", hyper=hyper)
    with pytest.raises(ConfigError, match=message):
        train(make_cfg("agent=shac", f"init_actor={path}"), tmp_path / "run")
    assert not (tmp_path / "run").exists()

"""SAC agents (``hyperl_sac``, ``sac``): networks, SACLoss wiring, and the whole pipeline as for TD3.

Mirrors ``test_nets.py`` (per-sample independence, gradients, init), ``test_train.py`` (smoke runs of
every env, one-line bad input) and ``test_train_resume.py`` (resume equality) for the SAC family, and
checks what is SAC's own: exploration by sampling, evaluation by ``tanh(loc)``, the entropy coefficient.
"""

from __future__ import annotations

import csv
import json
from dataclasses import asdict
from pathlib import Path

import pytest
import torch
from smoke_config import make_cfg
from tensordict import TensorDict
from test_train import run_cli
from test_train_resume import killed_after_checkpoints, read_rows
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.objectives import SACLoss

import hyperrl.training.train as trainer
from hyperrl.agents import AGENTS, build_agent
from hyperrl.agents.policy import load_policy, policy_record, read_policy_record, save_policy
from hyperrl.envs import GyreEnv, KSEnv
from hyperrl.evaluation.rollouts import evaluate_run
from hyperrl.nets import DeterministicPolicy, HyperGaussianActor
from hyperrl.training.persistence import METRIC_COLUMNS
from hyperrl.training.train import train

SAC_AGENTS = ["hyperl_sac", "sac"]
ENVS = ["gyre", "gyre_param", "ks", "ks_param"]
SMALL = {"hidden": [32], "embedding": [16, 24, 32]}
SLOW = pytest.mark.slow


def small(name: str) -> dict:
    return SMALL if AGENTS[name].arch == "hyper" else {"hidden": [32, 32]}


@pytest.fixture(scope="module")
def gyre():
    return GyreEnv(batch_size=[8], seed=0, A_range=(0.1, 0.4))


def _batch(env, n=32):
    with torch.no_grad():
        td = env.rollout(4, break_when_any_done=False)
    return td.reshape(-1)[:n]


# ---------------------------------------------------------------------------- networks
def test_hyper_gaussian_actor_loc_and_scale_are_per_sample():
    torch.manual_seed(0)
    net = HyperGaussianActor(obs_dim=3, params_dim=4, action_dim=2, hidden=8, embedding=(16, 16, 16)).double()
    obs, params = torch.rand(5, 3).double(), torch.rand(5, 4).double()
    loc, scale = net(obs, params)
    assert loc.shape == scale.shape == (5, 2) and bool((scale > 0).all())
    z = torch.cat((obs, params), -1)
    p = net.generate(z)
    for i in range(5):  # the main net of sample i, with ordinary matrix products and its own weights
        x = torch.relu((1 + p["g1"][i]) * (z[i] @ p["W1"][i]) + p["b1"][i])
        out = (1 + p["g2"][i]) * (x @ p["W2"][i]) + p["b2"][i]
        expected_loc, expected_scale = net.extract_normal(out)
        torch.testing.assert_close(loc[i], expected_loc, rtol=1e-12, atol=1e-12)
        torch.testing.assert_close(scale[i], expected_scale, rtol=1e-12, atol=1e-12)
    params2 = params.clone()
    params2[0] += 1.0  # another mu for sample 0 only
    loc2, scale2 = net(obs, params2)
    assert not torch.allclose(loc2[0], loc[0]) and not torch.allclose(scale2[0], scale[0])
    torch.testing.assert_close(loc2[1:], loc[1:], rtol=0, atol=0)
    torch.testing.assert_close(scale2[1:], scale[1:], rtol=0, atol=0)


def test_hyper_gaussian_actor_starts_broad_and_centred():
    torch.manual_seed(0)
    net = HyperGaussianActor(obs_dim=8, params_dim=2, action_dim=8)  # the paper's widths
    loc, scale = net(torch.randn(64, 8), torch.randn(64, 2))
    # output heads U(±0.008): pre-activations near 0, so loc near 0 and the biased softplus scale near 1
    assert loc.abs().max() < 0.1
    torch.testing.assert_close(scale, torch.ones_like(scale), rtol=0, atol=0.1)


# ---------------------------------------------------------------------------- SACLoss wiring
@pytest.mark.parametrize("name", SAC_AGENTS)
def test_sac_agent_is_built_on_sacloss_with_three_optimizers(gyre, name):
    agent = build_agent(name, gyre, small(name))
    assert isinstance(agent.loss, SACLoss) and not agent.loss.fixed_alpha
    assert agent.loss.loss_function == AGENTS[name].loss_function
    assert float(agent.loss.target_entropy) == -gyre.action_dim
    assert agent.config.policy_delay == 1  # actor and alpha step with every critic step
    optimizers = agent.optimizers()
    assert len(list(optimizers)) == 3
    assert optimizers.alpha.param_groups[0]["params"] == [agent.loss.log_alpha]
    assert optimizers.alpha.param_groups[0]["lr"] == agent.config.alpha_lr
    assert isinstance(agent.actor, DeterministicPolicy) and agent.exploration_policy is agent.actor.stochastic_actor


def test_sacloss_keeps_each_twin_critics_own_init(gyre):
    agent = build_agent("hyperl_sac", gyre, SMALL)
    w = agent.loss.qvalue_network_params["module", "layer2", "weight", "weight"]
    assert w.shape[0] == 2 and not torch.equal(w[0], w[1])
    assert w.abs().max() <= 0.008  # not redrawn between the min and max of one critic
    for i, critic in enumerate(agent.critics):  # the critic modules evaluate the loss's weights
        assert torch.equal(critic.module.layer2.weight.weight, w[i])


@pytest.mark.parametrize("deactivate_vmap", [True, False])
def test_gradients_reach_every_hypernetwork_parameter_and_the_entropy_coefficient(gyre, deactivate_vmap):
    torch.manual_seed(0)
    agent = build_agent("hyperl_sac", gyre, {**SMALL, "deactivate_vmap": deactivate_vmap})
    batch = _batch(gyre)
    loss = agent.loss
    critic_loss = agent.critic_loss(batch)
    assert torch.isfinite(critic_loss)
    critic_loss.backward()
    for key, p in loss.qvalue_network_params.flatten_keys().items():
        assert p.grad is not None and p.grad.abs().sum() > 0, key
    for key, p in loss.actor_network_params.flatten_keys().items():
        assert p.grad is None, f"critic loss leaked into actor {key}"
    assert loss.log_alpha.grad is None
    for p in loss.qvalue_network_params.flatten_keys().values():
        p.grad = None

    terms = agent.policy_losses(batch)
    assert set(terms) == {"actor", "alpha"}
    terms["actor"].backward()
    for key, p in loss.actor_network_params.flatten_keys().items():
        assert p.grad is not None and p.grad.abs().sum() > 0, key
    for key, p in loss.qvalue_network_params.flatten_keys().items():
        assert p.grad is None, f"actor loss leaked into critic {key}"
    assert loss.log_alpha.grad is None, "the actor loss must treat alpha as a constant"

    terms["alpha"].backward()
    assert loss.log_alpha.grad is not None and loss.log_alpha.grad.abs() > 0
    for p in loss.target_qvalue_network_params.flatten_keys().values():
        assert not p.requires_grad and p.grad is None


def test_entropy_coefficient_steps_towards_the_target_entropy(gyre):
    """Alpha falls while the policy is more random than the target entropy -dim(A), as Haarnoja et al. tune it."""
    torch.manual_seed(0)
    agent = build_agent("sac", gyre, {"hidden": [32, 32]})
    batch = _batch(gyre)
    optimizers = agent.optimizers()
    log_alpha = float(agent.loss.log_alpha.detach())
    log_prob = agent.loss.actor_loss(batch)[1]["log_prob"]  # of reparametrised samples of the policy
    assert float(-log_prob.mean()) > -gyre.action_dim  # the broad initial policy is above the target entropy
    for _ in range(5):
        agent.update(optimizers, batch, update_actor=True)
    assert float(agent.loss.log_alpha.detach()) < log_alpha


def test_exploration_samples_and_the_actor_acts_by_tanh_of_loc(gyre):
    torch.manual_seed(0)
    agent = build_agent("hyperl_sac", gyre, SMALL)
    td = gyre.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):  # the collector's setting
        a1 = agent.exploration_policy(td.clone())["action"]
        a2 = agent.exploration_policy(td.clone())["action"]
        deterministic = agent.actor(td.clone())
        again = agent.actor(td.clone())
    assert not torch.equal(a1, a2) and a1.abs().max() <= 1
    assert torch.equal(deterministic["action"], again["action"])
    torch.testing.assert_close(deterministic["action"], torch.tanh(deterministic["loc"]), rtol=0, atol=0)
    with torch.no_grad(), set_exploration_type(ExplorationType.DETERMINISTIC):  # what evaluate() sets
        torch.testing.assert_close(agent.exploration_policy(td.clone())["action"], deterministic["action"])


# ---------------------------------------------------------------------------- the pipeline
@pytest.mark.parametrize("env", ENVS)
@pytest.mark.parametrize("agent", SAC_AGENTS)
def test_smoke_run_of_both_sac_agents_on_every_env(tmp_path, agent, env):
    cfg = make_cfg(
        f"env={env}", f"agent={agent}", "protocol.n_envs=3", "protocol.total_episodes=6", "protocol.warmup_episodes=3"
    )
    summary = train(cfg, tmp_path)
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == METRIC_COLUMNS
    assert len(rows) == summary["episodes"] >= 6
    for r in rows:
        assert float(r["return"]) == pytest.approx(
            -(float(r["state_cost"]) + float(r["action_cost"])), rel=1e-4, abs=1e-4
        )
    assert int(rows[-1]["updates"]) == 3 * 3
    assert rows[-1]["actor_loss"] and rows[-1]["critic_loss"]  # the actor steps with every update
    evals = [r for r in rows if r["eval_return_mean"]]
    assert evals and summary["final_eval_return"] == pytest.approx(float(evals[-1]["eval_return_mean"]), rel=1e-5)
    ckpt = torch.load(tmp_path / "checkpoint.pt", weights_only=True)
    assert len(ckpt["optimizers"]) == 3 and "log_alpha" in ckpt["loss"]
    assert any(k.startswith("target_qvalue") for k in ckpt["loss"])
    assert float(ckpt["loss"]["log_alpha"]) != 0.0  # log(alpha_init = 1) moved


@pytest.mark.parametrize(
    ("agent", "env"),
    [("hyperl_sac", "gyre_param"), pytest.param("hyperl_sac", "ks_param", marks=pytest.mark.slow), ("sac", "gyre")],
)
def test_resume_after_checkpoint_matches_uninterrupted(tmp_path, agent, env):
    longer = "protocol.total_episodes=10"  # 5 iterations: cut after the third, two after updates began
    cfg = make_cfg(f"env={env}", f"agent={agent}", longer)
    trainer.train(cfg, tmp_path / "full")
    reference = read_rows(tmp_path / "full" / "metrics.csv")
    assert len(reference) == cfg.protocol.total_episodes

    with killed_after_checkpoints(3):  # after the first updates, so that optimiser and alpha states matter
        trainer.train(cfg, tmp_path / "cut")
    assert 0 < int(read_rows(tmp_path / "cut" / "metrics.csv")[-1]["updates"])
    assert len(read_rows(tmp_path / "cut" / "metrics.csv")) < len(reference)
    trainer.train(make_cfg(f"env={env}", f"agent={agent}", longer, "resume=true"), tmp_path / "cut")
    assert read_rows(tmp_path / "cut" / "metrics.csv") == reference
    full = torch.load(tmp_path / "full" / "checkpoint.pt", weights_only=True)["loss"]
    cut = torch.load(tmp_path / "cut" / "checkpoint.pt", weights_only=True)["loss"]
    assert torch.equal(full["log_alpha"], cut["log_alpha"])


@pytest.fixture(scope="module")
def sac_run(tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("hyperl_sac_run")
    summary = train(make_cfg("env=gyre_param", "agent=hyperl_sac"), run_dir)
    return run_dir, summary


def test_load_policy_of_a_sac_run_is_deterministic(sac_run):
    run_dir, summary = sac_run
    policy = load_policy(run_dir)
    assert isinstance(policy, DeterministicPolicy) and not policy.training
    assert policy.in_keys == ["observation", "params"] and "action" in policy.out_keys
    assert policy.record["agent"] == "hyperl_sac" and policy.record["episodes"] == summary["episodes"]
    env = GyreEnv(batch_size=[6], seed=3)
    td = env.reset()
    with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):  # even inside a collector
        first, second = policy(td.clone()), policy(td.clone())
    torch.testing.assert_close(first["action"], second["action"], rtol=0, atol=0)
    torch.testing.assert_close(first["action"], torch.tanh(first["loc"]), rtol=0, atol=0)
    # the file holds the trained policy: same weights as the checkpoint's loss
    ckpt = torch.load(run_dir / "checkpoint.pt", weights_only=True)["loss"]
    for key, value in policy.stochastic_actor.state_dict().items():
        assert torch.equal(value, ckpt[f"actor_network_params.{key}"]), key


def test_evaluate_run_reproduces_a_sac_runs_last_evaluation(sac_run):
    run_dir, summary = sac_run
    result = evaluate_run(run_dir)
    assert result["agent"] == "hyperl_sac" and result["episodes"] == 2  # the smoke protocol's eval episodes
    assert result["return_mean"] == pytest.approx(summary["final_eval_return"], rel=1e-4)


def test_td3_policy_files_without_the_sac_fields_still_load(tmp_path, gyre):
    """``actor.pt`` files written before ``algorithm``/``alpha_*`` existed load as the TD3 actor they hold."""
    agent = build_agent("td3", gyre)
    record = policy_record("td3", agent.config, agent.actor, (3, 4, 2), {"system": "gyre"})
    for key in ("algorithm", "alpha_init", "alpha_lr"):
        del record["agent_config"][key]
    save_policy(record, tmp_path / "actor.pt")
    policy = load_policy(tmp_path)
    assert not isinstance(policy, DeterministicPolicy)
    td = TensorDict({"observation": torch.rand(5, 3), "params": torch.rand(5, 4)}, [5])
    with torch.no_grad():
        torch.testing.assert_close(policy(td.clone())["action"], agent.actor(td.clone())["action"], rtol=0, atol=0)


def test_sac_policy_record_names_its_family(tmp_path, gyre):
    agent = build_agent("sac", gyre)
    save_policy(policy_record("sac", agent.config, agent.actor, (3, 4, 2), {"system": "gyre"}), tmp_path / "actor.pt")
    record = read_policy_record(tmp_path)
    assert record["format"] == 1 and record["agent_config"] == asdict(agent.config)
    assert record["agent_config"]["algorithm"] == "sac"


def test_sac_agents_build_on_the_ks_env():
    env = KSEnv(batch_size=[4], seed=0, burn_in=1.0)
    for name in SAC_AGENTS:
        agent = build_agent(name, env, small(name))
        with torch.no_grad(), set_exploration_type(ExplorationType.RANDOM):
            action = agent.exploration_policy(env.reset())["action"]
        assert action.shape == (4, env.action_dim) and action.abs().max() <= 1


# ---------------------------------------------------------------------------- command line
@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["agent=hyperl_sac", "env.A_range=[0.4,0.1]"], "A_range is reversed"),
        (["agent=hyperl_sac", "agent.alpha_lr=0"], "agent.alpha_lr must be a finite number > 0, got 0"),
        (
            ["agent=hyperl_sac", "agent.algorithm=ppo"],
            "agent.algorithm must be one of ['td3', 'sac', 'shac', 'dagger']",
        ),
        (["agent=hyperl_sacc"], "'hyperl_sac', 'hyperl_shac', 'sac'"),  # the unknown-agent line lists the agents
        # the same checks as test_train.py's, with this agent: in the slow suite (a process each)
        pytest.param(
            ["agent=hyperl_sac", "env=ks_param", "env.nu_range=[0.25,-0.25]"], "nu_range is reversed", marks=SLOW
        ),
        pytest.param(["agent=hyperl_sac", "protocol.eval_every=0"], "protocol.eval_every must be >= 1", marks=SLOW),
        pytest.param(["agent=hyperl_sac", "resume=true"], "no checkpoint.pt", marks=SLOW),
    ],
)
def test_bad_input_fails_in_one_line(tmp_path, args, message):
    result = run_cli("protocol=smoke", f"hydra.run.dir={tmp_path}", *args)
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    lines = [ln for ln in result.stderr.strip().splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("error: ") and message in lines[0], result.stderr
    assert not (tmp_path / "metrics.csv").exists()


@pytest.mark.slow
def test_multirun_of_hyperl_sac_over_seeds(tmp_path):
    args = ("protocol=smoke", "env=gyre_param", "agent=hyperl_sac", "seed=0,1,2", f"hydra.sweep.dir={tmp_path}", "-m")
    result = run_cli(*args, timeout=900)  # three runs in one process: minutes on a loaded 2-core machine
    assert result.returncode == 0, result.stderr[-2000:]
    summaries = sorted(tmp_path.rglob("summary.json"))
    assert sorted(json.loads(p.read_text())["seed"] for p in summaries) == [0, 1, 2]
    for path in summaries:
        assert evaluate_run(path.parent)["return_mean"] == pytest.approx(
            json.loads(path.read_text())["final_eval_return"], rel=1e-4
        )


def test_study_config_adds_the_sac_rows_to_the_cpu_study():
    from omegaconf import OmegaConf

    root = Path(__file__).resolve().parents[1]
    sac, param = (OmegaConf.load(root / "conf" / "study" / f"{n}.yaml") for n in ("sac", "param"))
    params = sac.hydra.sweeper.params
    assert params.agent.split(",") == SAC_AGENTS and params.env == "gyre_param,ks_param"
    assert params.seed == "0,1,2,3,4"
    assert sac.hydra.sweep == param.hydra.sweep and sac.defaults == param.defaults  # same folders and protocol

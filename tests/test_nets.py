"""Hypernetworks: per-sample correctness, init statistics, gradient flow, and TD3Loss under vmap."""

from __future__ import annotations

import math

import pytest
import torch

from hyperrl.agents import AGENTS, build_agent
from hyperrl.envs import GyreEnv, KSEnv
from hyperrl.nets import HyperActor, HyperCritic

SMALL = {"hidden": [32], "embedding": [16, 24, 32]}


def plain_two_layer(v, W1, b1, g1, W2, b2, g2, out_act):
    """The main network of one sample, written with ordinary matrix products."""
    x = torch.relu((1 + g1) * (v @ W1) + b1)
    return out_act((1 + g2) * (x @ W2) + b2)


@pytest.mark.parametrize("cls", [HyperActor, HyperCritic])
def test_each_sample_uses_its_own_generated_weights(cls):
    torch.manual_seed(0)
    net = cls(obs_dim=3, params_dim=4, action_dim=2, hidden=8, embedding=(16, 16, 16)).double()
    obs, params, action = torch.rand(5, 3).double(), torch.rand(5, 4).double(), torch.rand(5, 2).double()
    args = (obs, params) if cls is HyperActor else (obs, params, action)
    out = net(*args)
    z = torch.cat((obs, params), -1)
    weights = net.generate(z)
    act = torch.tanh if cls is HyperActor else (lambda t: t)
    for i in range(5):
        v = z[i] if cls is HyperActor else torch.cat((z[i], action[i]))
        expected = plain_two_layer(v, *(weights[k][i] for k in ("W1", "b1", "g1", "W2", "b2", "g2")), act)
        torch.testing.assert_close(out[i], expected, rtol=1e-12, atol=1e-12)
    # samples do not mix: changing sample 0 leaves the others unchanged
    obs2 = obs.clone()
    obs2[0] += 1.0
    out2 = net(*((obs2, params) if cls is HyperActor else (obs2, params, action)))
    assert not torch.allclose(out2[0], out[0])
    torch.testing.assert_close(out2[1:], out[1:], rtol=0, atol=0)


def test_leading_batch_dims_are_kept():
    net = HyperCritic(3, 4, 2, hidden=8, embedding=(8, 8, 8))
    assert net(torch.rand(2, 5, 3), torch.rand(2, 5, 4), torch.rand(2, 5, 2)).shape == (2, 5, 1)


def test_head_and_embedding_init_statistics():
    torch.manual_seed(0)
    net = HyperActor(obs_dim=8, params_dim=2, action_dim=8)  # the paper's widths
    for head, bound in ((net.layer1, 0.05), (net.layer2, 0.008)):
        for lin in (head.weight, head.bias, head.gain):
            w = lin.weight
            assert w.abs().max() <= bound
            # U(-b, b): mean 0, std b / sqrt(3)
            assert abs(w.mean().item()) < 0.02 * bound
            assert w.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.02)
            assert torch.count_nonzero(lin.bias) == 0
    for lin in (m for m in net.embedding.modules() if isinstance(m, torch.nn.Linear)):
        bound = 1 / (2 * math.sqrt(lin.in_features))
        assert lin.weight.abs().max() <= bound
        assert lin.weight.std().item() == pytest.approx(bound / math.sqrt(3), rel=0.1)
    assert [m.out_features for m in net.embedding if isinstance(m, torch.nn.Linear)] == [256, 512, 1024]


def _batch(env, n=32):
    with torch.no_grad():
        td = env.rollout(4, break_when_any_done=False)
    return td.reshape(-1)[:n]


@pytest.fixture(scope="module")
def gyre():
    return GyreEnv(batch_size=[8], seed=0, A_range=(0.1, 0.4))


def test_twin_critics_keep_their_own_init(gyre):
    agent = build_agent("hyperl", gyre, SMALL)
    w = agent.loss.qvalue_network_params["module", "layer2", "weight", "weight"]
    assert w.shape[0] == 2 and not torch.equal(w[0], w[1])
    assert w.abs().max() <= 0.008  # TD3Loss did not redraw them between min and max


@pytest.mark.parametrize("deactivate_vmap", [True, False])
def test_gradients_reach_every_hypernetwork_parameter_and_never_the_targets(gyre, deactivate_vmap):
    torch.manual_seed(0)
    agent = build_agent("hyperl", gyre, {**SMALL, "deactivate_vmap": deactivate_vmap})
    batch = _batch(gyre)
    critic_loss, _ = agent.loss.value_loss(batch)
    actor_loss, _ = agent.loss.actor_loss(batch)
    assert torch.isfinite(critic_loss) and torch.isfinite(actor_loss)
    critic_loss.backward()
    for key, p in agent.loss.qvalue_network_params.flatten_keys().items():
        assert p.grad is not None and p.grad.abs().sum() > 0, key
    for key, p in agent.loss.actor_network_params.flatten_keys().items():
        assert p.grad is None, f"critic loss leaked into actor {key}"
    actor_loss.backward()
    for key, p in agent.loss.actor_network_params.flatten_keys().items():
        assert p.grad is not None and p.grad.abs().sum() > 0, key
    for target in (agent.loss.target_actor_network_params, agent.loss.target_qvalue_network_params):
        for p in target.flatten_keys().values():
            assert not p.requires_grad and p.grad is None


def test_vmap_on_and_off_give_the_same_losses(gyre):
    batch = _batch(gyre)
    losses = []
    for deactivate in (True, False):
        torch.manual_seed(1)
        agent = build_agent("hyperl", gyre, {**SMALL, "deactivate_vmap": deactivate})
        torch.manual_seed(2)  # same target-policy smoothing noise
        losses.append((agent.loss.value_loss(batch)[0], agent.loss.actor_loss(batch)[0]))
    torch.testing.assert_close(losses[0][0], losses[1][0], rtol=1e-5, atol=1e-6)
    torch.testing.assert_close(losses[0][1], losses[1][1], rtol=1e-5, atol=1e-6)


def test_actor_loss_matches_torchrl_q1(gyre):
    """Our actor loss evaluates only Q1; TorchRL's evaluates both and keeps Q1: same value."""
    from torchrl.objectives import TD3Loss

    agent = build_agent("td3", gyre)
    batch = _batch(gyre)
    ours = agent.loss.actor_loss(batch)[0]
    theirs = TD3Loss.actor_loss(agent.loss, batch)[0]
    torch.testing.assert_close(ours, theirs)


# The replay-buffer families; SHAC and DAgger: tests/test_shac.py, tests/test_dagger.py.
@pytest.mark.parametrize("name", sorted(n for n, c in AGENTS.items() if c.algorithm in ("td3", "sac")))
@pytest.mark.parametrize("env_cls", [GyreEnv, KSEnv])
def test_every_agent_builds_acts_and_learns_one_step(name, env_cls):
    env = env_cls(batch_size=[4], seed=0, **({"burn_in": 1.0} if env_cls is KSEnv else {}))
    agent = build_agent(name, env, SMALL if AGENTS[name].arch == "hyper" else {"hidden": [16, 16]})
    td = agent.exploration_policy(env.reset())
    assert td["action"].shape == (4, env.action_dim) and td["action"].abs().max() <= 1
    batch = _batch(env, 16)
    before = {k: v.clone() for k, v in agent.loss.actor_network_params.flatten_keys().items()}
    actor_opt = agent.optimizers().actor
    agent.loss.actor_loss(batch)[0].backward()
    actor_opt.step()
    changed = [not torch.equal(before[k], v) for k, v in agent.loss.actor_network_params.flatten_keys().items()]
    assert any(changed)
    # the acting module shares the trained weights
    with torch.no_grad():
        obs = env.reset()
        acted = agent.actor(obs.clone())["action"]
        with agent.loss.actor_network_params.to_module(agent.loss.actor_network):
            trained = agent.loss.actor_network(obs.clone())["action"]
    torch.testing.assert_close(acted, trained, rtol=0, atol=0)


def test_nomu_reads_the_observation_only(gyre):
    agent = build_agent("td3_nomu", gyre)
    assert agent.actor.in_keys == ["observation"]
    assert all(c.in_keys == ["observation", "action"] for c in agent.critics)


def test_unknown_agent_and_bad_config():
    env = GyreEnv(seed=0)
    with pytest.raises(ValueError, match="unknown agent 'nope'"):
        build_agent("nope", env)
    with pytest.raises(ValueError, match="unknown keys"):
        build_agent("td3", env, {"hiden": [3]})
    with pytest.raises(ValueError, match="loss_function"):
        build_agent("td3", env, {"loss_function": "l3"})


def test_a_hypernetwork_agent_without_mu_reads_the_observation_alone():
    from hyperrl.agents import build_agent
    from hyperrl.envs import GyreEnv

    env = GyreEnv(batch_size=[4], seed=0)
    agent = build_agent("hyperl_nomu", env, {"hidden": [16], "embedding": [16, 16, 16]})
    assert agent.actor.in_keys == ["observation"]
    assert all(critic.in_keys == ["observation", "action"] for critic in agent.critics)
    td = env.reset()
    moved = td.clone().set("params", td["params"] + 1.0)
    assert torch.equal(agent.actor(td)["action"], agent.actor(moved)["action"])  # mu never reaches it

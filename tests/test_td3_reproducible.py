"""TD3 agents stay bit-identical: committed study runs must stay reproducible as the trainer grows.

Two checks. A portable one: the trainer's generic update step (critic, then the policy terms, then the
targets) is, for a TD3 agent, exactly the hand-written TD3 step it replaced. A platform-pinned one: smoke
runs reproduce the metrics and final actor weights recorded before the SAC agents were added
(``tests/data/td3_reference_runs.json``; exact floats depend on the CPU kernels, so it runs only there).
"""

from __future__ import annotations

import csv
import hashlib
import json
from pathlib import Path

import pytest
import torch
from smoke_config import make_cfg, skip_unless_recorded_here
from torchrl.objectives import SoftUpdate

from hyperrl.agents import build_agent
from hyperrl.envs import GyreEnv
from hyperrl.training.train import train

REFERENCE = Path(__file__).parent / "data" / "td3_reference_runs.json"


def hand_written_td3_update(agent, optimizers, batch, update_actor: bool) -> None:
    """The trainer's TD3 step before it served SAC as well (commit f19e002)."""
    actor_opt, critic_opt = optimizers
    critic_loss, _ = agent.loss.value_loss(batch)
    critic_opt.zero_grad(set_to_none=True)
    critic_loss.backward()
    critic_opt.step()
    if not update_actor:
        return
    actor_loss, _ = agent.loss.actor_loss(batch)
    actor_opt.zero_grad(set_to_none=True)
    actor_loss.backward()
    actor_opt.step()
    agent.target_updater.step()


def gyre_batches(steps: int) -> tuple[GyreEnv, list]:
    """A gyre env of 8 and its random-action rollout of ``steps`` steps, as replay batches of 16."""
    env = GyreEnv(batch_size=[8], seed=0)
    with torch.no_grad():
        return env, [td.reshape(-1) for td in env.rollout(steps, break_when_any_done=False).split(2, dim=1)]


def agent_update(agent, optimizers, batch, update_actor: bool):
    """The training loop's call: the agent's public update (``hyperrl.agents.td3.update`` for these agents)."""
    return agent.update(optimizers, batch, update_actor)


def small(name: str) -> dict:
    return {"hidden": [32], "embedding": [16, 16, 16]} if name == "hyperl" else {"hidden": [32, 32]}


def run_updates(name, env, batches, step=agent_update, torchrl_path=False):
    """A fresh ``name`` agent (seed 0) through ``step`` on ``batches`` (noise seed 1, actor every other update).

    ``torchrl_path``: through ``TD3Loss``'s own methods and TorchRL's ``SoftUpdate``, the reference.
    Returns what each step returned, the optimisers and the final loss state dict.
    """
    torch.manual_seed(0)
    agent = build_agent(name, env, small(name))
    if torchrl_path:
        agent.loss.bind_networks = False
        agent.target_updater = SoftUpdate(agent.loss, tau=agent.config.tau)
        assert agent.loss._bound_networks() is None
    else:
        assert agent.loss._bound_networks() is not None  # TD3 agents take the bound networks by default
    optimizers = agent.optimizers()
    torch.manual_seed(1)  # the same target-policy smoothing noise on both sides
    results = [step(agent, optimizers, batch, update_actor=i % 2 == 1) for i, batch in enumerate(batches)]
    return results, optimizers, agent.loss.state_dict()


@pytest.mark.parametrize("name", ["td3", "hyperl"])
def test_generic_update_is_the_td3_update(name):
    env, batches = gyre_batches(6)
    states = []
    for step in (agent_update, hand_written_td3_update):
        _, optimizers, state = run_updates(name, env, batches, step)
        assert len(optimizers) == 2  # actor and critic: the layout of the committed checkpoints
        states.append(state)
    assert states[0].keys() == states[1].keys()
    for key in states[0]:
        assert torch.equal(states[0][key], states[1][key]), key


def _weights_sha256(path: Path) -> str:
    state = torch.load(path, weights_only=True)["state_dict"]
    digest = hashlib.sha256()
    for key in sorted(state):
        digest.update(key.encode())
        digest.update(state[key].contiguous().numpy().tobytes())
    return digest.hexdigest()


@pytest.mark.parametrize("name", ["td3", "hyperl"])
def test_td3_smoke_runs_match_the_recorded_reference(tmp_path, name):
    reference = json.loads(REFERENCE.read_text())
    skip_unless_recorded_here(reference["platform"])
    train(make_cfg(f"agent={name}", "collector.reset_at_each_iter=true", *reference["overrides"]), tmp_path)
    with open(tmp_path / "metrics.csv", newline="") as fh:
        rows = [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]
    expected = reference["runs"][name]
    assert rows == expected["metrics"], "a TD3 run no longer reproduces: committed study runs would change"
    assert _weights_sha256(tmp_path / "actor.pt") == expected["actor_sha256"]


@pytest.mark.parametrize("name", ["td3", "td3_nomu", "td3_huber", "hyperl"])
def test_bound_networks_compute_torchrl_td3_losses_bit_for_bit(name):
    env, batches = gyre_batches(8)
    lean_losses, _, lean_state = run_updates(name, env, batches)
    ref_losses, _, ref_state = run_updates(name, env, batches, torchrl_path=True)
    for (lean_critic, lean_actor), (ref_critic, ref_actor) in zip(lean_losses, ref_losses, strict=True):
        assert torch.equal(lean_critic, ref_critic)
        assert (lean_actor is None and ref_actor is None) or torch.equal(lean_actor, ref_actor)
    for key in ref_state:
        assert torch.equal(lean_state[key], ref_state[key]), key


def test_bound_networks_follow_a_loaded_state_dict():
    """A checkpoint loaded after the first update (resume) is what the bound networks then compute with."""
    env, (batch,) = gyre_batches(2)
    agents = []
    for seed in (0, 1):
        torch.manual_seed(seed)
        agents.append(build_agent("td3", env, small("td3")))
    resumed, source = agents
    resumed.loss.actor_loss(batch)  # binds the networks to resumed's first weights
    resumed.loss.load_state_dict(source.loss.state_dict())
    for loss in ("value_loss", "actor_loss"):
        torch.manual_seed(2)
        expected = getattr(source.loss, loss)(batch)[0]
        torch.manual_seed(2)
        assert torch.equal(getattr(resumed.loss, loss)(batch)[0], expected), loss
    resumed.target_updater.step(), source.target_updater.step()
    for key, value in source.loss.state_dict().items():
        assert torch.equal(resumed.loss.state_dict()[key], value), key

"""The pure transition of each system is its env's step, bit for bit, and what planning and identification run on.

Every system (the gyre, KS and the reaction–diffusion example) is stepped over whole episodes, with goal
terminations, time limits, partial resets and the KS burn-in in between, and at every step the transition is
called beside the env on copies of the env's state, step count, clipped action and parameters: next state,
reward, costs and termination must be equal bit for bit (``torch.equal``), and so must the pure observation
(``env.observe``) of the state before and after the step and the env's ``"observation"``.
"""

from __future__ import annotations

import math
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDict
from torchrl.envs.utils import step_mdp

from hyperrl.control import mpc, planning_model
from hyperrl.control.models import TransitionModel, planning_model_class
from hyperrl.envs import GyreEnv, KSEnv, ParametricEnv
from hyperrl.envs.base import Transition

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "examples" / "reaction_diffusion"))

from reaction_diffusion import ReactionDiffusionEnv  # noqa: E402

GYRE_PARAM = dict(A_range=(0.1, 0.4), omega_range=(2 * math.pi / 10, 2 * math.pi / 2))


def make(system: str, batch_size, dtype=torch.float32) -> ParametricEnv:
    if system == "gyre":  # a generous goal disc, so that episodes terminate at different steps
        return GyreEnv(**GYRE_PARAM, batch_size=batch_size, seed=1, max_steps=60, goal_tolerance=0.05, dtype=dtype)
    if system == "ks":
        return KSEnv(nu_range=(-0.25, 0.25), batch_size=batch_size, seed=1, max_steps=25, burn_in=5.0, dtype=dtype)
    return ReactionDiffusionEnv(batch_size=batch_size, seed=1, max_steps=30, dtype=dtype)


def _flat(env: ParametricEnv, td_value: torch.Tensor) -> torch.Tensor:
    return td_value.reshape(env.n_envs, *td_value.shape[len(env.batch_size) :])


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
@pytest.mark.parametrize("batch_size", [[6], [2, 3]])
@pytest.mark.parametrize("system", ["gyre", "ks", "rd"])
def test_the_env_step_is_the_transition_bit_for_bit_over_whole_episodes(system, batch_size, dtype):
    env = make(system, batch_size, dtype)
    n, steps = env.n_envs, 2 * env.max_steps + 7
    generator = torch.Generator().manual_seed(5)
    td = env.reset()
    ends = terminations = partial_resets = 0
    for k in range(steps):
        if k == env.max_steps // 2:  # a partial reset in mid-episode: the rows' step counts part ways
            mask = (torch.arange(n) % 3 == 0).reshape(*env.batch_size, 1)
            td = env.reset(td.set("_reset", mask))
            partial_resets += 1
        state, count, params = env.state.reshape(n, -1).clone(), env._step_count.clone(), env._params.clone()
        # Beyond the box: the env clips, and the transition is handed the clipped action.
        action = 2.4 * torch.rand(*env.batch_size, env.action_dim, generator=generator, dtype=dtype) - 1.2
        assert torch.equal(_flat(env, td["observation"]), env.observe(state, count, params))
        expected = env.transition(state, count, action.reshape(n, -1).clamp(-1.0, 1.0), params)
        td = env.step(td.set("action", action))
        out = td["next"]
        assert torch.equal(_flat(env, out["observation"]), env.observe(expected.next_state, count + 1, params))
        assert torch.equal(env.state.reshape(n, -1), expected.next_state)
        assert torch.equal(_flat(env, out["reward"]).squeeze(-1), expected.reward)
        assert torch.equal(_flat(env, out["state_cost"]).squeeze(-1), expected.state_cost)
        assert torch.equal(_flat(env, out["action_cost"]).squeeze(-1), expected.action_cost)
        assert torch.equal(_flat(env, out["terminated"]).squeeze(-1), expected.terminated)
        assert expected.next_state.dtype == dtype and expected.terminated.dtype == torch.bool
        ends += int(out["done"].sum())
        terminations += int(out["terminated"].sum())
        td = env.maybe_reset(step_mdp(td))
    assert partial_resets and ends >= n  # episodes ended (and restarted) along the way
    assert terminations > 0 if system == "gyre" else terminations == 0  # the goal terminations agree too


@pytest.mark.parametrize("system", ["gyre", "ks", "rd"])
def test_the_transition_is_pure(system):
    env = make(system, [3])
    td = env.reset()
    before = (env.state, env._step_count.clone(), env._params.clone(), env.get_rng_state().clone())
    env.transition(env.state + 0.1, 4, torch.full((3, env.action_dim), 0.5), td["params"] * 1.01)
    after = (env.state, env._step_count, env._params, env.get_rng_state())
    assert all(torch.equal(a, b) for a, b in zip(before, after, strict=True))


@pytest.mark.parametrize("system", ["gyre", "ks", "rd"])
def test_one_call_evaluates_candidates_and_broadcasts(system):
    """``(instances, candidates)`` from ``(instances, 1)`` states and params: each candidate as if alone."""
    env = make(system, [3], torch.float64)
    td = env.reset()
    candidates = 2 * torch.rand(3, 5, env.action_dim, generator=torch.Generator().manual_seed(0), dtype=torch.float64)
    out = env.transition(env.state[:, None], 2, candidates - 1, td["params"][:, None])
    assert out.next_state.shape == (3, 5, env.state_dim)
    for field in ("reward", "state_cost", "action_cost", "terminated"):
        assert getattr(out, field).shape == (3, 5)
    alone = env.transition(env.state, 2, candidates[:, 3] - 1, td["params"])
    torch.testing.assert_close(out.next_state[:, 3], alone.next_state, rtol=1e-12, atol=1e-12)
    torch.testing.assert_close(out.reward[:, 3], alone.reward, rtol=1e-12, atol=1e-12)
    assert torch.equal(out.reward, -(out.state_cost + out.action_cost))


@pytest.mark.parametrize("system", ["gyre", "ks", "rd"])
def test_autograd_differentiates_through_the_transition(system):
    env = make(system, [2], torch.float64)
    td = env.reset()
    state = env.state.requires_grad_(True)
    action = torch.full((2, env.action_dim), 0.3, dtype=torch.float64, requires_grad=True)
    params = td["params"].clone().requires_grad_(True)
    state_1 = env.transition(state, 0, action, params)
    out = env.transition(state_1.next_state, 1, action, params)
    grads = torch.autograd.grad(out.reward.sum() + out.next_state.square().sum(), (state, action, params))
    for grad in grads:
        assert torch.isfinite(grad).all() and grad.abs().max() > 0


def test_the_reaction_diffusion_parameter_gradient_matches_finite_differences():
    """mu enters through a matrix exponential: its gradient is computed fresh, not from the env's cache."""
    env = make("rd", [2], torch.float64)
    td = env.reset()
    action = torch.full((2, env.action_dim), 0.3, dtype=torch.float64)
    params = td["params"].clone().requires_grad_(True)
    (grad,) = torch.autograd.grad(env.transition(env.state, 0, action, params).next_state.sum(), params)
    eps = 1e-6
    for i in range(2):
        shift = torch.zeros_like(params)
        shift[:, i] = eps
        plus = env.transition(env.state, 0, action, (params + shift).detach()).next_state.sum(-1)
        minus = env.transition(env.state, 0, action, (params - shift).detach()).next_state.sum(-1)
        torch.testing.assert_close(grad[:, i], (plus - minus) / (2 * eps), rtol=1e-6, atol=1e-8)


def test_the_ks_transition_leaves_divergence_to_the_env_guard():
    env = KSEnv(nu_range=(-0.25, 0.25), batch_size=[2], seed=0, max_steps=10, burn_in=1.0)
    td = env.reset()
    state = env.state.clone()
    x = 22.0 * torch.arange(64) / 64
    state[1] = 1e4 * (torch.cos(2 * math.pi * x / 22) + torch.sin(4 * math.pi * x / 22))  # blows up in one step
    td = env.reset(TensorDict({"params": td["params"], "state": state}, [2]))
    expected = env.transition(state, 0, torch.zeros(2, 8), td["params"])
    assert not torch.isfinite(expected.next_state[1]).all()
    with pytest.warns(RuntimeWarning, match="became non-finite"):
        out = env.step(td.set("action", torch.zeros(2, 8)))["next"]
    assert torch.equal(env.state[1], state[1])  # the guard kept the last finite state and ended the episode
    assert out["truncated"][:, 0].tolist() == [False, True]
    assert torch.equal(env.state[0], expected.next_state[0])
    assert torch.equal(out["reward"][:, 0], expected.reward)


class NoTransition(GyreEnv):
    """A user's system without a transition (its ``_step`` would be written by hand)."""

    system_name = None
    transition = ParametricEnv.transition


def test_a_system_without_a_transition_says_so_in_one_line():
    assert GyreEnv.has_transition() and KSEnv.has_transition() and ReactionDiffusionEnv.has_transition()
    assert not ParametricEnv.has_transition() and not NoTransition.has_transition()
    with pytest.raises(ValueError, match=r"^[\w.]*NoTransition has no transition to plan through$"):
        planning_model(NoTransition(batch_size=[1], seed=0))
    with pytest.raises(NotImplementedError, match="NoTransition has no transition"):
        NoTransition(batch_size=[1], seed=0).transition(torch.zeros(2), 0, torch.zeros(2), torch.zeros(4))


def test_a_system_with_a_transition_and_no_planning_model_is_planned_for_by_the_generic_model():
    assert ReactionDiffusionEnv.planning_model is None
    assert planning_model_class(ReactionDiffusionEnv) is TransitionModel
    env = ReactionDiffusionEnv(batch_size=[2], seed=0, max_steps=10)
    rollout = mpc(env, horizon=5, iterations=3, replan_every=5)
    assert rollout["next", "reward"].shape == (2, 10, 1)


def test_transition_of_expands_what_does_not_vary():
    out = Transition.of(torch.zeros(2, 3, 4), torch.ones(2, 1), torch.zeros(2, 3), torch.tensor(True))
    assert out.state_cost.shape == out.terminated.shape == out.reward.shape == (2, 3)
    assert out.terminated.all() and (out.reward == -1).all()

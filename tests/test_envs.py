"""The batched TorchRL environments (SPEC §2-4, §7) and their gymnasium adapters."""

from __future__ import annotations

import math
import warnings

import gymnasium
import numpy as np
import pytest
import torch
from gymnasium.utils.env_checker import check_env
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

import hyperrl  # noqa: F401  (registers the gymnasium ids)
from hyperrl.dynamics import KSSolver, gyre_step
from hyperrl.envs import GyreEnv, KSEnv

OMEGA = 2 * math.pi / 10
BURN = 5.0  # short burn-in keeps the KS tests fast; the default (100 time units) is tested separately
KS_FIXED = dict(nu_range=(0.0, 0.0))
KS_PARAM = dict(nu_range=(-0.25, 0.25))
GYRE_FIXED: dict = {}
GYRE_PARAM = dict(A_range=(0.1, 0.4), omega_range=(2 * math.pi / 10, 2 * math.pi / 2))
SENSORS = 4 + 8 * torch.arange(8)  # grid indices (j + 1/2) N / n_sensors for N = 64, 8 sensors


def make(kind: str, **kwargs):
    if kind.startswith("ks"):
        return KSEnv(burn_in=BURN, **(KS_PARAM if kind == "ks_param" else KS_FIXED), **kwargs)
    return GyreEnv(**(GYRE_PARAM if kind == "gyre_param" else GYRE_FIXED), **kwargs)


KINDS = ["ks", "ks_param", "gyre", "gyre_param"]


def fixed_actions(env, n: int, seed: int = 0) -> list[torch.Tensor]:
    g = torch.Generator().manual_seed(seed)
    shape = (*env.batch_size, env.action_dim)
    return [2 * torch.rand(shape, generator=g) - 1 for _ in range(n)]


def replay(actions: list[torch.Tensor]):
    it = iter(actions)

    def policy(td):
        td["action"] = next(it)
        return td

    return policy


# ---------------------------------------------------------------------------------------- specs
@pytest.mark.parametrize("batch_size", [[], [3]])
@pytest.mark.parametrize("kind", KINDS)
def test_check_env_specs(kind, batch_size):
    env = make(kind, batch_size=batch_size, seed=0)
    assert type(env) in (KSEnv, GyreEnv)  # not silently wrapped (e.g. in a FrameSkipTransform)
    check_env_specs(env)
    td = env.rollout(3)
    assert td.batch_size == (*batch_size, 3)
    assert td["next", "observation"].shape == (*batch_size, 3, env.obs_dim)
    assert td["params"].shape == (*batch_size, 3, env.params_dim)


def test_ks_defaults_follow_the_paper():
    """Burn-in of 100 time units (1000 solver steps), 1000 control steps of 2 solver steps each."""
    env = KSEnv(seed=0)
    assert env.burn_in_steps == 1000
    assert env.frame_skip == 2 and env.max_steps == 1000
    assert env.control_interval == pytest.approx(0.2)
    assert env.solver.dt == pytest.approx(0.1)
    assert env.obs_dim == 8 and env.params_dim == 2 and env.action_dim == 8
    td = env.rollout(1005, break_when_any_done=True)
    assert td.batch_size == (1000,)  # the episode is exactly 1000 control steps
    assert td["next", "truncated"][-1].item() and not td["next", "truncated"][:-1].any()
    assert not td["next", "terminated"].any()


def test_ks_burn_in_is_uncontrolled_solver_steps_at_the_episode_nu():
    """Same seed with and without burn-in: same parameters and initial draw, then 1000 solver steps."""
    kwargs = dict(nu_range=(-0.25, 0.25), batch_size=[2], seed=7)
    burnt = KSEnv(burn_in=100.0, **kwargs)
    fresh = KSEnv(burn_in=0.0, **kwargs)
    burnt.reset()
    fresh.reset()
    nu = fresh.params["nu"]
    assert torch.equal(burnt.params["nu"], nu) and (nu.abs() > 0).all()
    assert (fresh.state**2).mean() < 0.2  # the small smooth initial draw
    expected = fresh.solver.advance(fresh.state, torch.zeros(2, 8), nu, 1000)
    assert torch.allclose(burnt.state, expected, atol=1e-5)
    assert (burnt.state**2).mean() > 0.5  # on the attractor


def test_ks_step_is_frame_skip_solver_steps():
    env = make("ks_param", batch_size=[3], seed=1)
    td = env.reset()
    solver = KSSolver(dtype=torch.float32)
    for a in fixed_actions(env, 3):
        before, nu = env.state, env.params["nu"]
        td["action"] = a
        td = env.step(td)["next"]
        assert torch.allclose(env.state, solver.advance(before, a, nu, 2), atol=1e-5)
        assert torch.equal(td["observation"], env.state[:, SENSORS])


# ---------------------------------------------------------------------------------------- resets
def _advance(env, n_steps: int):
    td = env.reset()
    for a in fixed_actions(env, n_steps):
        td["action"] = a
        td = env.step(td)["next"]
    return td


def _check_only_masked_rows_changed(env, before, mask):
    state, params, count = before
    keep, reset = ~mask[:, 0], mask[:, 0]
    assert torch.equal(env.state[keep], state[keep])
    assert torch.equal(env._params[keep], params[keep])
    assert torch.equal(env._step_count[keep], count[keep])
    assert (env._step_count[reset] == 0).all()
    assert (env.state[reset] != state[reset]).any(-1).all()
    assert (env._params[reset] != params[reset]).any(-1).all()  # freshly sampled parameters
    for i, key in enumerate(env.param_names):
        assert torch.equal(env.params[key], env._params[:, i])


@pytest.mark.parametrize("kind", KINDS)
def test_partial_reset_touches_only_masked_rows(kind):
    n = 4
    env = make(kind, batch_size=[n], seed=2)
    _advance(env, 3)
    before = (env.state, env._params.clone(), env._step_count.clone())
    assert (before[2] == 3).all()
    mask = torch.tensor([[True], [False], [True], [False]])
    out = env.reset(TensorDict({"_reset": mask}, batch_size=[n]))
    _check_only_masked_rows_changed(env, before, mask)
    # reset rows of the returned data are the new episode (torchrl pads the others, absent from the input)
    assert torch.equal(out["params"][mask[:, 0]], env._params[mask[:, 0]])
    assert not out["done"].any()


@pytest.mark.parametrize("kind", KINDS)
def test_partial_reset_through_maybe_reset(kind):
    """The collector's path: rows flagged done in the step output are reset, the others keep their data."""
    n = 4
    env = make(kind, batch_size=[n], seed=3)
    td = _advance(env, 2)
    before = (env.state, env._params.clone(), env._step_count.clone())
    mask = torch.tensor([[False], [True], [False], [True]])
    td["done"], td["truncated"] = mask.clone(), mask.clone()
    obs_before, params_before = td["observation"].clone(), td["params"].clone()
    out = env.maybe_reset(td)
    _check_only_masked_rows_changed(env, before, mask)
    keep = ~mask[:, 0]
    assert torch.equal(out["observation"][keep], obs_before[keep])
    assert torch.equal(out["params"][keep], params_before[keep])
    assert torch.equal(out["params"], env._params)
    assert not out["done"].any()


def test_rollout_resets_a_terminated_row_with_new_params():
    env = make("gyre_param", batch_size=[3], seed=4)
    params = torch.tensor([[1.0, 0.5, 0.1, OMEGA]] * 3)
    start = torch.tensor([[1.01, 0.5], [0.2, 0.2], [1.8, 0.8]])  # row 0 reaches its target at once
    td = env.reset(TensorDict({"params": params, "state": start}, batch_size=[3]))
    out = env.rollout(3, auto_reset=False, tensordict=td, break_when_any_done=False)
    assert out["next", "terminated"][:, 0].tolist() == [[True], [False], [False]]
    assert not torch.equal(out["params"][0, 1], params[0])  # a new episode, new parameters
    assert torch.equal(out["params"][1:, 1], params[1:])
    assert out["observation"][0, 1, 2] == 0  # its step counter restarted


@pytest.mark.parametrize("kind", KINDS)
def test_determinism_by_seed(kind):
    def rollout(seed: int):
        env = make(kind, batch_size=[2], seed=seed)
        return env.rollout(6, policy=replay(fixed_actions(env, 6)), break_when_any_done=False)

    a, b, c = rollout(11), rollout(11), rollout(12)
    for key in ("observation", "params"):
        assert torch.equal(a[key], b[key])
        assert torch.equal(a["next", key], b["next", key])
    assert torch.equal(a["next", "reward"], b["next", "reward"])
    assert not torch.equal(a["next", "observation"], c["next", "observation"])
    assert not torch.equal(a["params"], c["params"])
    # set_seed on an existing env reproduces too
    env = make(kind, batch_size=[2], seed=0)
    env.set_seed(11)
    d = env.rollout(6, policy=replay(fixed_actions(env, 6)), break_when_any_done=False)
    assert torch.equal(a["next", "observation"], d["next", "observation"])


def test_ks_reset_with_given_params_and_state():
    env = make("ks_param", batch_size=[2], seed=3)
    params = torch.tensor([[1.5, 0.1], [-2.0, -0.2]])
    td = env.reset(TensorDict({"params": params}, batch_size=[2]))
    assert torch.equal(td["params"], params)
    assert torch.equal(env.params["y_ref"], params[:, 0]) and torch.equal(env.params["nu"], params[:, 1])
    x = 22.0 * torch.arange(64) / 64
    state = torch.stack((torch.sin(2 * math.pi * x / 22), 0.5 * torch.cos(4 * math.pi * x / 22)))
    td = env.reset(TensorDict({"params": params, "state": state}, batch_size=[2]))
    assert torch.equal(env.state, state)  # used as is at the start of control, no burn-in
    assert torch.equal(td["observation"], state[:, SENSORS])
    assert torch.equal(td["params"], params)


def test_ks_full_state_sensors():
    env = KSEnv(n_sensors=64, burn_in=BURN, seed=0)
    td = env.reset()
    assert torch.equal(td["observation"], env.state)


def test_gyre_reset_with_given_params_and_state():
    env = make("gyre_param", batch_size=[2], seed=3)
    params = torch.tensor([[1.2, 0.3, 0.25, 1.0], [0.4, 0.7, 0.35, 2.0]])
    start = torch.tensor([[0.5, 0.5], [1.5, 0.2]])
    td = env.reset(TensorDict({"params": params, "state": start}, batch_size=[2]))
    assert torch.equal(td["params"], params) and torch.equal(env.state, start)
    assert torch.equal(td["observation"], torch.cat((start, torch.zeros(2, 1)), -1))
    for i, name in enumerate(("x_target", "y_target", "A", "omega")):
        assert torch.equal(env.params[name], params[:, i])


def test_gyre_sampled_params_lie_in_their_ranges():
    env = make("gyre_param", batch_size=[256], seed=4)
    td = env.reset()
    p, pos = td["params"], td["observation"][:, :2]
    assert ((p[:, 0] >= 0.1) & (p[:, 0] <= 1.9) & (p[:, 1] >= 0.1) & (p[:, 1] <= 0.9)).all()
    assert ((p[:, 2] >= 0.1) & (p[:, 2] <= 0.4)).all() and p[:, 2].std() > 0.05
    assert ((p[:, 3] >= 2 * math.pi / 10 - 1e-6) & (p[:, 3] <= math.pi + 1e-6)).all()
    assert ((pos[:, 0] >= 0.1) & (pos[:, 0] <= 1.9) & (pos[:, 1] >= 0.1) & (pos[:, 1] <= 0.9)).all()
    assert torch.equal(td["observation"][:, 2], torch.zeros(256))
    fixed = make("gyre", batch_size=[8], seed=4).reset()["params"]
    assert torch.allclose(fixed[:, 2], torch.full((8,), 0.1)) and torch.allclose(fixed[:, 3], torch.full((8,), OMEGA))


# ---------------------------------------------------------------------------------------- rewards
def test_ks_reward_is_minus_state_and_action_cost_of_the_state_before_the_step():
    env = make("ks_param", batch_size=[3], seed=5)
    td = env.reset()
    for a in fixed_actions(env, 4):
        y, y_ref = env.state, env.params["y_ref"]
        td["action"] = a
        out = env.step(td)["next"]
        state_cost = ((y - y_ref[:, None]) ** 2).mean(-1, keepdim=True)
        action_cost = 0.1 * (a**2).mean(-1, keepdim=True)
        assert torch.allclose(out["state_cost"], state_cost, rtol=1e-6)
        assert torch.allclose(out["action_cost"], action_cost, rtol=1e-6)
        assert torch.allclose(out["reward"], -state_cost - action_cost, rtol=1e-6)
        after = ((env.state - y_ref[:, None]) ** 2).mean(-1, keepdim=True)
        assert not torch.allclose(after, state_cost)  # the state *before* the action is the one costed
        td = out


def test_gyre_reward_and_dynamics_use_the_position_before_the_step_and_the_true_time():
    env = make("gyre_param", batch_size=[3], seed=6, max_steps=50)
    td = env.reset()
    for k, a in enumerate(fixed_actions(env, 5)):
        p, params = env.state, env._params.clone()
        target, A, omega = params[:, :2], params[:, 2], params[:, 3]
        td["action"] = a
        out = env.step(td)["next"]
        state_cost = ((p - target) ** 2).sum(-1, keepdim=True)
        action_cost = 0.1 * (a**2).sum(-1, keepdim=True)
        assert torch.allclose(out["state_cost"], state_cost, rtol=1e-6)
        assert torch.allclose(out["action_cost"], action_cost, rtol=1e-6)
        assert torch.allclose(out["reward"], -state_cost - action_cost, rtol=1e-6)
        # control velocity 0.2 a, held over the step, from the true time t = k dt; position clamped
        expected = gyre_step(p.double(), 0.1 * k, 0.2 * a.double(), A.double(), 0.25, omega.double(), 0.1)
        expected = expected.clamp(min=torch.zeros(2, dtype=torch.float64), max=torch.tensor([2.0, 1.0]).double())
        assert torch.allclose(env.state.double(), expected, atol=1e-5)
        assert torch.allclose(out["observation"][:, 2], torch.full((3,), (k + 1) / 50))
        td = out


def test_gyre_observe_phase_appends_the_flows_phase_and_changes_nothing_else():
    plain, phased = (make("gyre_param", batch_size=[3], seed=6, observe_phase=flag) for flag in (False, True))
    actions = fixed_actions(plain, 20)
    rollouts = [env.rollout(20, replay(actions), break_when_any_done=False) for env in (plain, phased)]
    assert rollouts[1]["observation"].shape == (3, 20, 5)
    for key in ("params", ("next", "reward")):  # the same seed and actions: the same episodes
        assert torch.equal(rollouts[0][key], rollouts[1][key])
    assert torch.equal(rollouts[1]["observation"][..., :3], rollouts[0]["observation"])
    step = np.rint(rollouts[0]["observation"][..., 2].double().numpy() * phased.max_steps)  # a reset row restarts
    phase = rollouts[1]["params"][..., 3].double().numpy() * step * phased.dt
    expected = np.stack((np.sin(phase), np.cos(phase)), axis=-1)
    np.testing.assert_allclose(rollouts[1]["observation"][..., 3:].numpy(), expected, atol=1e-5)
    check_env_specs(phased)


def test_gyre_position_is_clamped_to_the_domain():
    env = GyreEnv(batch_size=[1], seed=0)
    env.reset(TensorDict({"state": torch.tensor([[0.01, 0.5]])}, batch_size=[1]))
    td = TensorDict({"action": torch.tensor([[-1.0, 0.0]])}, batch_size=[1])
    for _ in range(3):
        env.step(td)
    assert env.state[0, 0].item() == 0.0


# ---------------------------------------------------------------------------------------- done flags
def test_gyre_terminates_at_the_target():
    env = make("gyre", batch_size=[2], seed=0)
    params = torch.tensor([[1.0, 0.5, 0.1, OMEGA], [1.0, 0.5, 0.1, OMEGA]])
    start = torch.tensor([[1.01, 0.5], [0.3, 0.2]])  # row 0 starts next to its target
    td = env.reset(TensorDict({"params": params, "state": start}, batch_size=[2]))
    td["action"] = torch.zeros(2, 2)
    out = env.step(td)["next"]
    assert ((env.state[0] - params[0, :2]) ** 2).sum() < 0.005
    assert out["terminated"].tolist() == [[True], [False]]
    assert out["done"].tolist() == [[True], [False]]
    assert not out["truncated"].any()


@pytest.mark.parametrize("kind", KINDS)
def test_time_limit_truncates_without_terminating(kind):
    env = make(kind, batch_size=[2], seed=0, max_steps=3)
    params = None
    if kind.startswith("gyre"):  # targets far from the starts, so the particle cannot arrive in 3 steps
        params = torch.tensor([[1.8, 0.8, 0.1, OMEGA], [1.8, 0.8, 0.1, OMEGA]])
        td = env.reset(TensorDict({"params": params, "state": torch.full((2, 2), 0.2)}, batch_size=[2]))
    else:
        td = env.reset()
    for k in range(3):
        td["action"] = torch.zeros(2, env.action_dim)
        out = env.step(td)["next"]
        assert not out["terminated"].any()
        assert out["truncated"].all() == (k == 2) and out["done"].all() == (k == 2)
        assert torch.equal(out["done"], out["truncated"])
        td = out


def test_ks_non_finite_state_truncates_with_a_warning_and_keeps_observations_finite():
    env = make("ks", batch_size=[2], seed=0)
    x = 22.0 * torch.arange(64) / 64
    huge = 1e4 * (torch.cos(2 * math.pi * x / 22) + torch.sin(4 * math.pi * x / 22))
    normal = torch.cos(2 * math.pi * x / 22)
    params = torch.zeros(2, 2)
    td = env.reset(TensorDict({"params": params, "state": torch.stack((huge, normal))}, batch_size=[2]))
    td["action"] = torch.zeros(2, 8)
    with pytest.warns(RuntimeWarning, match="non-finite"):
        out = env.step(td)["next"]
    assert out["truncated"].tolist() == [[True], [False]]
    assert out["done"].tolist() == [[True], [False]] and not out["terminated"].any()
    for key in ("observation", "params", "reward", "state_cost", "action_cost"):
        assert torch.isfinite(out[key]).all(), key
    assert torch.isfinite(env.state).all()
    assert torch.allclose(env.state[1], KSSolver().advance(normal, torch.zeros(8), 0.0, 2), atol=1e-6)


def test_ks_nonfinite_rows_can_be_reset():
    env = make("ks", batch_size=[2], seed=0)
    x = 22.0 * torch.arange(64) / 64
    huge = 1e4 * torch.cos(2 * math.pi * x / 22)
    td = env.reset(TensorDict({"state": torch.stack((huge, torch.cos(2 * math.pi * x / 22)))}, batch_size=[2]))
    td["action"] = torch.zeros(2, 8)
    with pytest.warns(RuntimeWarning):
        out = env.step(td)["next"]
    env.reset(TensorDict({"_reset": out["done"]}, batch_size=[2]))
    assert env.state.abs().max() < 10  # a fresh episode on the attractor scale


# ---------------------------------------------------------------------------------------- gymnasium
GYM_IDS = {
    "hyperrl/KuramotoSivashinsky-v0": (8, 2, 8),
    "hyperrl/KuramotoSivashinskyParam-v0": (8, 2, 8),
    "hyperrl/DoubleGyre-v0": (3, 4, 2),
    "hyperrl/DoubleGyreParam-v0": (3, 4, 2),
}


@pytest.mark.filterwarnings("ignore:.*Box observation space.*:UserWarning")
@pytest.mark.parametrize("env_id", list(GYM_IDS))
def test_gymnasium_ids(env_id):
    obs_dim, params_dim, action_dim = GYM_IDS[env_id]
    kwargs = {"burn_in": BURN} if "Kuramoto" in env_id else {}
    env = gymnasium.make(env_id, **kwargs)
    check_env(env.unwrapped)
    assert env.observation_space.shape == (obs_dim + params_dim,)
    assert env.action_space.shape == (action_dim,)
    obs, info = env.reset(seed=0)
    assert obs.shape == (obs_dim + params_dim,) and obs.dtype == np.float32
    inner = env.unwrapped.env
    params = inner.params
    if "Kuramoto" in env_id:
        np.testing.assert_array_equal(obs[:obs_dim], inner.state[SENSORS].numpy())
        np.testing.assert_allclose(obs[obs_dim:], [params["y_ref"].item(), params["nu"].item()])
        if env_id.endswith("Sivashinsky-v0"):
            assert obs[-1] == 0.0  # nu = 0 in the fixed task
    else:
        np.testing.assert_array_equal(obs[:2], inner.state.numpy())
        assert obs[2] == 0.0
        np.testing.assert_allclose(obs[3:], [params[k].item() for k in ("x_target", "y_target", "A", "omega")])
        if env_id == "hyperrl/DoubleGyre-v0":
            np.testing.assert_allclose(obs[5:], [0.1, OMEGA], rtol=1e-6)
    obs2, reward, terminated, truncated, info = env.step(env.action_space.sample())
    assert obs2.shape == obs.shape and np.isfinite(reward)
    assert reward == pytest.approx(-(info["state_cost"] + info["action_cost"]), rel=1e-6)
    # same seed, same first observation
    np.testing.assert_array_equal(env.reset(seed=0)[0], obs)
    env.close()


def test_gymnasium_reset_options_set_params_and_state():
    env = gymnasium.make("hyperrl/DoubleGyreParam-v0")
    params, start = [1.0, 0.5, 0.3, 1.5], [0.2, 0.8]
    obs, _ = env.reset(seed=0, options={"params": params, "state": start})
    np.testing.assert_allclose(obs, [*start, 0.0, *params], rtol=1e-6)


def test_gymnasium_episode_is_truncated_by_the_time_limit():
    env = gymnasium.make("hyperrl/DoubleGyre-v0", max_steps=5)
    env.reset(seed=0, options={"params": [1.9, 0.9, 0.1, OMEGA], "state": [0.1, 0.1]})
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        flags = [env.step(np.zeros(2, dtype=np.float32))[2:4] for _ in range(5)]
    assert flags[-1] == (False, True) and all(f == (False, False) for f in flags[:-1])

"""Model-based optimal control: the planning model is the env, its gradients are right, the planners optimise.

The convex case checks ``open_loop`` against an independent solver (scipy's L-BFGS-B on a numpy cost written
from the equations, not from the package); the improvement tests check MPC against zero, random and
gradient-only control on fixed instances; the CLI tests check ``oc_gap.csv`` and its one-line errors.
"""

from __future__ import annotations

import csv
import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from scipy.optimize import minimize
from tensordict import TensorDict

from hyperrl.agents import AGENTS, build_actor
from hyperrl.agents.policy import policy_record, save_policy
from hyperrl.control import (
    CRUDE_MPC,
    horizon_return,
    mpc,
    open_loop,
    planning_model,
    policy_rollout,
    replay,
    start_state,
)
from hyperrl.control.command import main
from hyperrl.control.gap import MethodResult
from hyperrl.control.tables import REACH_COLUMNS, format_markdown, gap_rows
from hyperrl.envs import GyreEnv, KSEnv, make_env
from hyperrl.envs.rollouts import rollout_returns

GYRE_PARAM = {
    "name": "gyre_param",
    "system": "gyre",
    "A_range": [0.1, 0.4],
    "omega_range": [2 * math.pi / 10, 2 * math.pi / 2],
    "eps": 0.25,
    "max_steps": 800,
    "alpha": 0.1,
}
KS_PARAM = {
    "name": "ks_param",
    "system": "ks",
    "nu_range": [-0.25, 0.25],
    "y_ref_range": [-3.0, 3.0],
    "n_sensors": 8,
    "burn_in": 100.0,
    "max_steps": 1000,
    "frame_skip": 2,
    "alpha": 0.1,
}


def _returns(rollout) -> torch.Tensor:
    return rollout_returns(rollout)["return"]


# ------------------------------------------------------------------------------------ the model is the env
@pytest.mark.parametrize("system", ["gyre", "ks"])
def test_model_return_equals_env_return(system):
    """The planning model's return of a random action sequence is the env's, row for row (same arithmetic)."""
    if system == "gyre":
        env = make_env(GYRE_PARAM, batch_size=6, seed=3, max_steps=300)
    else:
        env = make_env(KS_PARAM, batch_size=3, seed=3, max_steps=60)
    td = env.reset()
    instances = start_state(env, td)
    actions = 2 * torch.rand(env.n_envs, env.max_steps, env.action_dim, generator=torch.Generator().manual_seed(0)) - 1
    env_return = _returns(replay(env, td, actions))
    model_return = horizon_return(planning_model(env), instances["state"], 0, actions, instances["params"])
    torch.testing.assert_close(model_return, env_return, rtol=1e-4, atol=1e-3)
    if system == "gyre":  # some random walks reach their target: the termination is part of what agrees
        assert (rollout_returns(replay(env, env.reset(instances), actions))["length"] < env.max_steps).any()


def test_rollouts_have_env_rollout_keys_and_shape():
    env = GyreEnv(A_range=(0.1, 0.4), batch_size=[3], seed=0, max_steps=12)
    reference = env.rollout(12, break_when_any_done=False)
    out_open = open_loop(env, iterations=2)
    out_mpc = mpc(env, horizon=6, iterations=1, replan_every=3, candidates=8, elites=2)
    for out in (out_open, out_mpc):
        assert set(out.keys(True)) == set(reference.keys(True))
        assert out.shape == reference.shape == torch.Size([3, 12])


def test_policy_rollout_matches_torchrl_rollout():
    """Our stepping loop gives the same first-episode returns as ``env.rollout`` with the same policy."""
    env = make_env(GYRE_PARAM, batch_size=5, seed=1, max_steps=200)
    torch.manual_seed(0)
    policy = build_actor(AGENTS["td3"], env.obs_dim, env.params_dim, env.action_dim).eval()
    instances = start_state(env, env.reset())
    ours, seconds = policy_rollout(env, env.reset(instances.clone()), policy)
    with torch.no_grad():
        theirs = env.rollout(
            200, policy, tensordict=env.reset(instances.clone()), auto_reset=False, break_when_any_done=False
        )
    torch.testing.assert_close(_returns(ours), _returns(theirs))
    assert seconds > 0


# ------------------------------------------------------------------------------------ gradients
def _fd_check(env, td, horizon: int, n_coords: int, eps: float, rtol: float) -> None:
    """Autograd gradient of the model's return vs central differences of the *real env's* return."""
    instances = start_state(env, td)
    gen = torch.Generator().manual_seed(1)
    actions = (1.6 * torch.rand(env.n_envs, horizon, env.action_dim, generator=gen, dtype=torch.float64) - 0.8).to(
        env.dtype
    )
    a = actions.clone().requires_grad_(True)
    model_return = horizon_return(planning_model(env), instances["state"], 0, a, instances["params"])
    (grad,) = torch.autograd.grad(model_return.sum(), a)
    flat = torch.randperm(horizon * env.action_dim, generator=gen)[:n_coords]
    for index in flat.tolist():
        j, i = divmod(index, env.action_dim)
        plus, minus = actions.clone(), actions.clone()
        plus[:, j, i] += eps
        minus[:, j, i] -= eps
        r_plus = _returns(replay(env, env.reset(instances.clone()), plus))
        r_minus = _returns(replay(env, env.reset(instances.clone()), minus))
        fd = (r_plus - r_minus) / (2 * eps)
        torch.testing.assert_close(grad[:, j, i], fd, rtol=rtol, atol=rtol * fd.abs().max().item())
    assert grad.abs().max() > 0


def test_gradient_matches_finite_difference_ks_float64():
    env = KSEnv(nu_range=(-0.25, 0.25), batch_size=[3], seed=4, burn_in=20.0, max_steps=8, dtype=torch.float64)
    _fd_check(env, env.reset(), horizon=8, n_coords=12, eps=1e-6, rtol=1e-5)


def test_gradient_matches_finite_difference_gyre():
    env = GyreEnv(A_range=(0.2, 0.4), omega_range=(0.6, 3.0), batch_size=[4], seed=0, max_steps=30, dtype=torch.float64)
    td = env.reset(
        TensorDict(
            {
                # Starts and targets far apart and away from the walls: no clamping, no termination (kinks).
                "params": torch.tensor(
                    [[1.6, 0.7, 0.2, 1.0], [0.4, 0.3, 0.3, 2.0], [1.5, 0.2, 0.4, 3.0], [0.5, 0.8, 0.25, 0.7]]
                ),
                "state": torch.tensor([[0.4, 0.4], [1.5, 0.6], [0.5, 0.7], [1.4, 0.3]]),
            },
            [4],
        ).to(torch.float64)
    )
    _fd_check(env, td, horizon=30, n_coords=12, eps=1e-6, rtol=1e-5)


# ------------------------------------------------------------------------------------ convex case
def _scipy_qp(start: np.ndarray, target: np.ndarray, steps: int, step: float, alpha: float) -> float:
    """min sum_k |p_k - target|^2 + alpha |a_k|^2 with p_{k+1} = p_k + step a_k, a in [-1, 1]^2 (no flow)."""

    def cost_and_grad(x: np.ndarray) -> tuple[float, np.ndarray]:
        a = x.reshape(steps, 2)
        # p_k = start + step * sum_{j<k} a_j for k = 0..steps-1 (the cost is on the state before each action).
        p = start + step * np.vstack([np.zeros((1, 2)), np.cumsum(a, axis=0)[:-1]])
        err = p - target
        cost = float(np.sum(err**2) + alpha * np.sum(a**2))
        # d cost / d a_j = 2 alpha a_j + 2 step sum_{k>j} err_k
        tail = np.cumsum(err[::-1], axis=0)[::-1]  # tail[k] = sum_{i>=k} err_i
        later = np.vstack([tail[1:], np.zeros((1, 2))])
        grad = 2 * alpha * a + 2 * step * later
        return cost, grad.ravel()

    result = minimize(cost_and_grad, np.zeros(2 * steps), jac=True, method="L-BFGS-B", bounds=[(-1, 1)] * (2 * steps))
    assert result.success, result.message
    return result.fun


def test_open_loop_solves_the_convex_case_like_scipy():
    """No flow, no goal termination, a short episode: a box-constrained QP; open_loop within 1% of L-BFGS-B."""
    steps = 20
    env = GyreEnv(A_range=(0.0, 0.0), goal_tolerance=0.0, max_steps=steps, batch_size=[4], seed=0)
    # Near targets (interior optimum) and far ones (saturated actions): both kinds of optimum.
    starts = torch.tensor([[0.5, 0.5], [1.0, 0.3], [0.2, 0.2], [1.2, 0.8]])
    targets = torch.tensor([[0.6, 0.45], [1.1, 0.35], [1.5, 0.8], [0.3, 0.2]])
    params = torch.cat((targets, torch.zeros(4, 1), torch.full((4, 1), 1.0)), dim=-1)
    td = env.reset(TensorDict({"params": params, "state": starts}, [4]))
    rollout = open_loop(env, td, iterations=60, lr=0.2)  # 40 already come within 0.4% (measured)
    ours = -_returns(rollout).double().numpy()
    reference = np.array(
        [
            _scipy_qp(s.double().numpy(), t.double().numpy(), steps, env.speed * env.dt, env.alpha)
            for s, t in zip(starts, targets, strict=True)
        ]
    )
    zero_cost = -_returns(
        replay(env, env.reset(TensorDict({"params": params, "state": starts}, [4])), torch.zeros(4, steps, 2))
    )
    assert (reference < 0.9 * zero_cost.double().numpy()).all()  # the optimum is far from doing nothing
    np.testing.assert_array_less(ours, 1.01 * reference)
    np.testing.assert_array_less(
        0.99 * reference, ours + 1e-6
    )  # and scipy's optimum is not beaten (a true lower bound)


# ------------------------------------------------------------------------------------ improvement
def _mpc_case(env_cfg, n: int, max_steps: int, seed: int):
    env = make_env(env_cfg, batch_size=n, seed=seed, max_steps=max_steps)
    instances = start_state(env, env.reset())
    zero = _returns(replay(env, env.reset(instances.clone()), torch.zeros(n, max_steps, env.action_dim))).mean()
    random_actions = 2 * torch.rand(n, max_steps, env.action_dim, generator=torch.Generator().manual_seed(seed)) - 1
    rand = _returns(replay(env, env.reset(instances.clone()), random_actions)).mean()
    return env, instances, float(zero), float(rand)


def test_mpc_beats_zero_random_and_gradient_only_on_the_gyre_short():
    """Small budgets, short episodes (the full-episode defaults are the slow test below)."""
    env, instances, zero, rand = _mpc_case(GYRE_PARAM, n=4, max_steps=120, seed=11)
    sampling = mpc(env, env.reset(instances.clone()), horizon=60, iterations=2, candidates=32, elites=8)
    gradient_only = mpc(env, env.reset(instances.clone()), settings=CRUDE_MPC["gyre"], horizon=30, iterations=5)
    ours, theirs = float(_returns(sampling).mean()), float(_returns(gradient_only).mean())
    assert ours > zero and ours > rand
    assert ours > theirs, (ours, theirs)


def test_mpc_beats_zero_and_random_on_ks_short():
    env, instances, zero, rand = _mpc_case(KS_PARAM, n=3, max_steps=60, seed=5)
    ours = float(_returns(mpc(env, env.reset(instances.clone()), horizon=10, iterations=5)).mean())
    assert ours > zero and ours > rand, (ours, zero, rand)


@pytest.mark.slow
def test_default_mpc_beats_references_on_full_gyre_episodes():
    env, instances, zero, rand = _mpc_case(GYRE_PARAM, n=8, max_steps=800, seed=21)
    ours = float(_returns(mpc(env, env.reset(instances.clone()))).mean())
    gradient_only = float(_returns(mpc(env, env.reset(instances.clone()), settings=CRUDE_MPC["gyre"])).mean())
    assert ours > zero and ours > rand
    assert ours > gradient_only, (ours, gradient_only)


@pytest.mark.slow
def test_default_mpc_beats_references_on_full_ks_episodes():
    env, instances, zero, rand = _mpc_case(KS_PARAM, n=4, max_steps=1000, seed=21)
    ours = float(_returns(mpc(env, env.reset(instances.clone()))).mean())
    assert ours > 0.2 * zero and ours > rand, (ours, zero, rand)  # zero control pays y_ref^2 + <s^2> every step


# ------------------------------------------------------------------------------------ the CLI
def _save_run(folder: Path, agent: str, env_cfg: dict, seed: int, finished: bool = True) -> Path:
    folder.mkdir(parents=True)
    env = make_env(env_cfg, batch_size=1, seed=0)
    torch.manual_seed(seed)
    actor = build_actor(AGENTS[agent], env.obs_dim, env.params_dim, env.action_dim)
    dims = (env.obs_dim, env.params_dim, env.action_dim)
    save_policy(policy_record(agent, AGENTS[agent], actor, dims, env_cfg, seed=seed), folder / "actor.pt")
    if finished:
        (folder / "summary.json").write_text(json.dumps({"seed": seed}))
    return folder


TINY_MPC = ["--mpc-horizon", "8", "--mpc-iterations", "1", "--mpc-candidates", "8", "--mpc-elites", "2"]


def test_cli_writes_the_gap_on_identical_instances(tmp_path, capsys):
    runs = tmp_path / "runs"
    for agent, seed in (("td3", 0), ("td3", 1), ("td3_nomu", 0)):
        _save_run(runs / agent / f"seed{seed}", agent, GYRE_PARAM, seed)
    _save_run(runs / "td3_2layers" / "seed0", "td3_2layers", GYRE_PARAM, 0, finished=False)  # skipped
    out = tmp_path / "gap"
    argv = [str(runs), "--episodes", "3", "--out", str(out), "--max-steps", "15", "--open-loop-iterations", "2"]
    assert main([*argv, *TINY_MPC]) == 0
    with open(out / "oc_gap.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0]) == [
        "env",
        "agent",
        "seed",
        "episodes",
        "return_mean",
        "return_std",
        "normalized",
        "seconds_per_step",
        *REACH_COLUMNS,  # after the columns the SPEC fixes
    ]
    assert [(r["agent"], r["seed"]) for r in rows] == [
        ("td3", "0"),
        ("td3", "1"),
        ("td3_nomu", "0"),
        ("mpc", ""),
        ("open_loop", ""),
        ("zero", ""),
        ("random", ""),
    ]
    by_agent = {r["agent"]: r for r in rows}
    assert float(by_agent["mpc"]["normalized"]) == pytest.approx(1.0)
    assert float(by_agent["random"]["normalized"]) == pytest.approx(0.0)
    assert all(r["env"] == "gyre_param" and r["episodes"] == "3" for r in rows)
    assert float(by_agent["mpc"]["seconds_per_step"]) > float(by_agent["td3"]["seconds_per_step"]) > 0
    # Every controller faced the same instances: same mu and the same first observation, instance by instance.
    with open(out / "oc_episodes.csv", newline="") as fh:
        episodes = list(csv.DictReader(fh))
    assert len(episodes) == 7 * 3
    instance_keys = ["x_target", "y_target", "A", "omega", "obs0", "obs1", "obs2"]
    for i in range(3):
        starts = {tuple(e[k] for k in instance_keys) for e in episodes if e["instance"] == str(i)}
        assert len(starts) == 1
    assert len({tuple(e[k] for k in instance_keys) for e in episodes}) == 3  # and the instances differ
    for name in ("oc_gap.md", "oc_gap.png", "oc_gap.json"):
        assert (out / name).stat().st_size > 0
    meta = json.loads((out / "oc_gap.json").read_text())
    assert meta["seeds_present"] == {"td3": [0, 1], "td3_nomu": [0]} and meta["mpc"]["horizon"] == 8
    assert "| mpc |" in (out / "oc_gap.md").read_text()
    assert "| mpc |" in capsys.readouterr().out


def test_the_gap_reports_how_often_and_how_fast_each_controller_reaches_the_gyre_goal(tmp_path):
    runs = tmp_path / "runs"
    wide_goal = GYRE_PARAM | {"goal_tolerance": 0.12}  # a goal 0.35 wide: MPC reaches 6 of these 8 in 1 to 27 steps
    _save_run(runs / "td3" / "seed0", "td3", wide_goal, 0)
    out = tmp_path / "gap"
    assert main([str(runs), "--episodes", "8", "--out", str(out), "--max-steps", "40", *TINY_MPC]) == 0
    with open(out / "oc_gap.csv", newline="") as fh:
        rows = {r["agent"]: r for r in csv.DictReader(fh)}
    with open(out / "oc_episodes.csv", newline="") as fh:
        lengths = [int(e["length"]) for e in csv.DictReader(fh) if e["agent"] == "mpc"]
    mpc = rows["mpc"]
    rate, mean = float(mpc["reach_rate"]), float(mpc["return_mean"])
    assert 0 < rate < 1, "the instances should split into reaching and never-reaching episodes"
    # An episode shorter than the time limit ended at its goal; 8 instances give rates in eighths.
    assert rate == pytest.approx(sum(n < 40 for n in lengths) / 8)
    reached = [n for n in lengths if n < 40]
    assert float(mpc["steps_to_reach"]) == pytest.approx(float(np.median(reached)))
    split = rate * float(mpc["return_reached"]) + (1 - rate) * float(mpc["return_not_reached"])
    assert split == pytest.approx(mean, rel=1e-5), "the cost split recombines to the mean return"
    for row in rows.values():
        if row["reach_rate"] in ("0.0", "0"):
            assert row["steps_to_reach"] == "" and row["return_reached"] == ""
    assert "| reached | steps to reach |" in (out / "oc_gap.md").read_text()


def test_the_reach_columns_are_empty_for_a_system_that_cannot_terminate():
    assert GyreEnv.terminates and not KSEnv.terminates
    n = 4
    results = [
        MethodResult(name, None, -torch.arange(1.0, n + 1), torch.full((n,), 10), torch.zeros(n, dtype=torch.bool),
                     0.0, 0.0, torch.zeros(n, 2), torch.zeros(n, 8))
        for name in ("mpc", "random")
    ]  # fmt: skip
    rows = gap_rows(results, "ks_param", terminates=KSEnv.terminates)
    assert all(row[k] is None for row in rows for k in REACH_COLUMNS)
    assert "reached" not in format_markdown(rows, {"env": "ks_param", "episodes": n, "seed": 0})


def _one_line_error(capsys, argv) -> str:
    with pytest.raises(SystemExit) as info:
        main(argv)
    assert info.value.code == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and err.count("\n") == 1, err
    return err


def test_cli_bad_input_is_one_line(tmp_path, capsys):
    out = tmp_path / "out"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert "holds no run" in _one_line_error(capsys, [str(empty), "--episodes", "2", "--out", str(out)])
    _save_run(tmp_path / "a" / "gyre", "td3", GYRE_PARAM, 0)
    _save_run(tmp_path / "a" / "ks", "td3", KS_PARAM, 0)
    err = _one_line_error(capsys, [str(tmp_path / "a"), "--episodes", "2", "--out", str(out)])
    assert "different envs" in err and "gyre_param" in err and "ks_param" in err
    gyre_run = str(tmp_path / "a" / "gyre")
    assert "--episodes must be >= 1" in _one_line_error(capsys, [gyre_run, "--episodes", "0", "--out", str(out)])
    assert "does not exist" in _one_line_error(capsys, [str(tmp_path / "nope"), "--out", str(out)])
    renamed = tmp_path / "policy.pt"
    renamed.write_bytes((tmp_path / "a" / "gyre" / "actor.pt").read_bytes())
    assert "is not a run's actor.pt" in _one_line_error(capsys, [str(renamed), "--out", str(out)])
    assert "horizon" in _one_line_error(capsys, [gyre_run, "--out", str(out), "--mpc-horizon", "0"])
    assert "invalid int" in _one_line_error(capsys, [gyre_run, "--out", str(out), "--episodes", "x"])
    assert not out.exists()  # nothing was written


def test_cli_entry_point_fails_in_one_line(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "hyperrl.control", str(tmp_path), "--episodes", "4", "--out", str(tmp_path / "o")],
        capture_output=True,
        text=True,
        timeout=600,  # importing torch on a loaded 2-core machine can take minutes
    )
    assert result.returncode == 2
    assert result.stderr.startswith("error: ") and result.stderr.count("\n") == 1
    assert not (tmp_path / "o").exists()

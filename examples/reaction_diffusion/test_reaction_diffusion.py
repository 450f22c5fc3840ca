"""The reaction-diffusion system against independent solvers: scipy's ODE integrator and Riccati solver."""

from __future__ import annotations

import doctest
import importlib

import numpy as np
import pytest
import torch
from lqr import cost_matrices, lqr_policy, optimal_cost, riccati, stationary_gain
from reaction_diffusion import ReactionDiffusionEnv, rd_operator
from scipy.integrate import solve_ivp
from scipy.linalg import solve_discrete_are
from torchrl.envs.utils import check_env_specs

from hyperrl.envs import make_env
from hyperrl.envs.rollouts import rollout_from, rollout_returns

MU = torch.tensor([[0.2, 0.0], [0.45, 0.7], [0.6, 1.0]], dtype=torch.float64)


def test_exact_step_matches_solve_ivp_on_the_semi_discrete_ode():
    env = ReactionDiffusionEnv(batch_size=[3], seed=0, dtype=torch.float64)
    td = env.reset(env.reset().set("params", MU))
    A, B = (m.numpy() for m in env.continuous_model(MU))
    y = env.state.numpy()
    rng = np.random.default_rng(0)
    for _ in range(2):  # two steps, two different held actions
        action = rng.uniform(-1, 1, size=(3, env.action_dim))
        td = env.step(td.set("action", torch.as_tensor(action)))["next"]
        for i in range(3):
            sol = solve_ivp(
                lambda t, z, i=i, a=action[i]: A[i] @ z + B @ a, (0.0, env.dt), y[i], rtol=1e-12, atol=1e-14
            )
            assert np.allclose(env.state[i].numpy(), sol.y[:, -1], rtol=1e-9, atol=1e-11)
        y = env.state.numpy()


def test_the_operator_has_the_central_difference_spectrum_and_unstable_waves():
    n, length, diffusion = 16, 2 * np.pi, 0.1
    h = length / n
    lam, c = 0.45, 0.7
    lam_t, c_t = torch.tensor(lam, dtype=torch.float64), torch.tensor(c, dtype=torch.float64)
    A = rd_operator(lam_t, c_t, n_points=n, length=length, diffusion=diffusion).numpy()
    theta = 2 * np.pi * np.arange(n) / n  # k h for the grid's wavenumbers
    expected = lam - diffusion * (2 - 2 * np.cos(theta)) / h**2 - 1j * c * np.sin(theta) / h
    distance = np.abs(np.linalg.eigvals(A)[:, None] - expected[None, :])
    assert distance.min(0).max() < 1e-9 and distance.min(1).max() < 1e-9  # the same set, each found
    # The longest waves (k = 1) grow without control over the whole training range: lam > D k^2.
    growth_k1 = 0.2 - diffusion * (2 - 2 * np.cos(theta[1])) / h**2
    assert growth_k1 > 0


def test_stationary_gain_matches_scipy_discrete_are():
    env = ReactionDiffusionEnv(batch_size=[1], seed=0)
    A, B = env.discrete_model(MU)
    Q, R = cost_matrices(env)
    K, P = stationary_gain(A, B, Q, R)
    for i in range(len(MU)):
        a, b, q, r = A[i].numpy(), B[i].numpy(), Q.numpy(), R.numpy()
        p = solve_discrete_are(a, b, q, r)
        k = np.linalg.solve(r + b.T @ p @ b, b.T @ p @ a)
        assert np.allclose(P[i].numpy(), p, rtol=1e-8, atol=1e-10)
        assert np.allclose(K[i].numpy(), k, rtol=1e-8, atol=1e-10)


def test_finite_horizon_recursion_matches_a_naive_numpy_recursion():
    env = ReactionDiffusionEnv(batch_size=[1], seed=0)
    A, B = env.discrete_model(MU)
    Q, R = cost_matrices(env)
    K, P0 = riccati(A, B, Q, R, env.max_steps)
    assert K.shape == (len(MU), env.max_steps, env.action_dim, env.state_dim)
    for i in range(len(MU)):
        a, b, q, r = A[i].numpy(), B[i].numpy(), Q.numpy(), R.numpy()
        p = np.zeros_like(a)
        gains = []
        for _ in range(env.max_steps):
            k = np.linalg.inv(r + b.T @ p @ b) @ b.T @ p @ a
            p = q + a.T @ p @ a - a.T @ p @ b @ k
            gains.append(k)
        assert np.allclose(P0[i].numpy(), p, rtol=1e-9, atol=1e-12)
        assert np.allclose(K[i].numpy(), np.stack(gains[::-1]), rtol=1e-9, atol=1e-12)
    assert torch.count_nonzero(K[:, -1]) == 0  # the last action only pays: the next state is not costed


@pytest.mark.parametrize("dtype", [torch.float64, torch.float32])
def test_lqr_return_through_the_env_is_the_bound_when_nothing_saturates(dtype):
    env = ReactionDiffusionEnv(batch_size=[64], seed=1, dtype=dtype)
    start = env.reset()
    bound = -optimal_cost(env, start["params"], env.state)
    policy = lqr_policy(env)
    returns = rollout_returns(rollout_from(env, policy, start.select("params").set("state", env.state)))["return"]
    returns = returns.double().reshape(-1)
    free = policy.module.saturated == 0
    assert free.double().mean() >= 0.95  # the chosen alpha and initial scale: LQR seldom saturates
    rtol = 1e-9 if dtype is torch.float64 else 1e-4
    assert torch.allclose(returns[free], bound[free], rtol=rtol)
    assert bool((returns <= bound + rtol * bound.abs()).all())  # nothing beats the unconstrained optimum


def test_the_bound_is_optimal_against_perturbed_gains_and_random_actions():
    env = ReactionDiffusionEnv(batch_size=[16], seed=2, dtype=torch.float64)
    start = env.reset()
    bound = -optimal_cost(env, start["params"], env.state)
    policy = lqr_policy(env)
    policy.module._gains_for(start["params"])
    policy.module._gains = policy.module._gains * 1.05  # a slightly detuned feedback
    detuned = rollout_returns(rollout_from(env, policy, start.select("params").set("state", env.state)))["return"]
    random = rollout_returns(rollout_from(env, None, start.select("params").set("state", env.state)))["return"]
    assert bool((detuned.reshape(-1) < bound).all())
    assert random.mean() < detuned.mean()


def test_mpc_through_the_transition_comes_within_a_percent_of_the_exact_optimum():
    from hyperrl.control import mpc, start_state

    env = ReactionDiffusionEnv(batch_size=[8], seed=1)
    instances = start_state(env, env.reset())
    bound = -optimal_cost(env, instances["params"], instances["state"])
    returns = rollout_returns(mpc(env, env.reset(instances.clone())))["return"].double().reshape(-1)
    assert bool((returns <= bound + 1e-4 * bound.abs()).all())  # the unconstrained optimum is a bound
    assert float((returns / bound).mean()) < 1.01  # the default (generic) MPC: 0.3% on 32 such episodes


def test_check_env_specs_and_the_contract():
    for batch in ([3], [2, 2]):
        check_env_specs(ReactionDiffusionEnv(batch_size=batch, seed=0))
    env = make_env({"system": "reaction_diffusion.ReactionDiffusionEnv", "c_range": [0.5, 0.5]}, batch_size=5, seed=0)
    td = env.reset()
    assert torch.all(td["params"][:, 1] == 0.5)
    assert env.physical_params == ("lam", "c") == env.param_names


def test_noisy_mu_works_and_sysid_says_in_one_line_that_the_system_has_no_identification_problem():
    from torchrl.envs import TransformedEnv

    from hyperrl.estimation import make_params_transform

    cfg = {"name": "rd", "system": "reaction_diffusion.ReactionDiffusionEnv"}
    env = TransformedEnv(make_env(cfg, batch_size=4, seed=0), make_params_transform("noisy:0.1", cfg))
    td = env.rollout(3)
    assert not torch.equal(td["params"], td["true_params"])
    with pytest.raises(ValueError, match="ReactionDiffusionEnv has no identification problem"):
        make_params_transform("sysid", cfg)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"lam_range": (0.6, 0.2)}, "lam_range is reversed"),
        ({"dt": 0.0}, "dt must be a positive number"),
        ({"n_init_modes": 40}, "n_init_modes=40 exceeds"),
        ({"max_steps": 0}, "max_steps must be an integer >= 1"),
    ],
)
def test_bad_arguments_are_one_line_value_errors(kwargs, message):
    with pytest.raises(ValueError, match=message):
        ReactionDiffusionEnv(batch_size=[1], **kwargs)


@pytest.mark.parametrize("module", ["reaction_diffusion", "lqr"])
def test_docstring_examples_run(module):
    flags = doctest.ELLIPSIS | doctest.NORMALIZE_WHITESPACE
    result = doctest.testmod(importlib.import_module(module), optionflags=flags)
    assert result.attempted > 0 and result.failed == 0

"""Invalid arguments fail early with a one-line ValueError that names the problem."""

from __future__ import annotations

import math
from contextlib import contextmanager

import pytest
import torch
from tensordict import TensorDict

from hyperrl.dynamics import KSSolver, ftle_field, gyre_step
from hyperrl.envs import GyreEnv, KSEnv


@contextmanager
def raises_one_line(match: str):
    """``pytest.raises(ValueError, match=...)`` that also checks the message is a single, non-empty line."""
    with pytest.raises(ValueError, match=match) as info:
        yield info
    message = str(info.value)
    assert message.strip() and "\n" not in message, f"not a one-line message: {message!r}"


# ---------------------------------------------------------------------------------------- ranges
@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: KSEnv(nu_range=(0.25, -0.25)), r"nu_range is reversed"),
        (lambda: KSEnv(y_ref_range=(3.0, -3.0)), r"y_ref_range is reversed"),
        (lambda: GyreEnv(A_range=(0.4, 0.1)), r"A_range is reversed"),
        (lambda: GyreEnv(omega_range=(math.pi, 2 * math.pi / 10)), r"omega_range is reversed"),
    ],
)
def test_reversed_range(factory, match):
    with raises_one_line(match):
        factory()


@pytest.mark.parametrize(
    "factory, match",
    [
        (lambda: KSEnv(nu_range=()), r"nu_range must be a \(low, high\) pair"),
        (lambda: KSEnv(nu_range=(0.1, 0.2, 0.3)), r"nu_range must be a \(low, high\) pair"),
        (lambda: KSEnv(nu_range=None), r"nu_range must be a \(low, high\) pair"),
        (lambda: GyreEnv(A_range=("a", "b")), r"A_range must be a \(low, high\) pair"),
        (lambda: GyreEnv(A_range=(0.1,)), r"A_range must be a \(low, high\) pair"),
        (lambda: KSEnv(nu_range=(0.0, float("nan"))), r"nu_range must be finite"),
        (lambda: GyreEnv(omega_range=(0.5, float("inf"))), r"omega_range must be finite"),
        (lambda: GyreEnv(start_range=((0.1, 1.9),)), r"start_range must be"),
        (lambda: GyreEnv(target_range=((0.1, 2.5), (0.1, 0.9))), r"target_range\[x\].*leaves the domain"),
    ],
)
def test_empty_or_invalid_range(factory, match):
    with raises_one_line(match):
        factory()


def test_fixed_value_is_a_range_with_equal_ends():
    KSEnv(nu_range=(0.1, 0.1), burn_in=0.0)
    GyreEnv(A_range=(0.2, 0.2))


# ---------------------------------------------------------------------------------------- sizes
@pytest.mark.parametrize("n_sensors", [7, 0, 65, -8])
def test_n_sensors_must_divide_the_grid(n_sensors):
    with raises_one_line(rf"n_sensors={n_sensors} must be a positive divisor of n_points=64"):
        KSEnv(n_sensors=n_sensors)


@pytest.mark.parametrize("batch_size", [[], [3]])
@pytest.mark.parametrize("make", [lambda bs: KSEnv(batch_size=bs, burn_in=0.0), lambda bs: GyreEnv(batch_size=bs)])
def test_wrong_action_shape_at_step(make, batch_size):
    env = make(batch_size)
    td = env.reset()
    td["action"] = torch.zeros(*batch_size, env.action_dim + 1)
    with raises_one_line(r"action must have shape"):
        env.step(td)


def test_wrong_given_params_or_state_shape_at_reset():
    env = KSEnv(batch_size=[2], burn_in=0.0)
    with raises_one_line(r"'params' must have shape \(2, 2\)"):
        env.reset(TensorDict({"params": torch.zeros(2, 3)}, batch_size=[2]))
    with raises_one_line(r"'state' must have shape \(2, 64\)"):
        env.reset(TensorDict({"state": torch.zeros(2, 32)}, batch_size=[2]))
    with raises_one_line(r"'state' contains non-finite values"):
        env.reset(TensorDict({"state": torch.full((2, 64), float("nan"))}, batch_size=[2]))


# ---------------------------------------------------------------------------------------- time steps
@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), float("inf")])
def test_non_positive_dt(dt):
    with raises_one_line(r"dt must be a positive finite number"):
        KSSolver(dt=dt)
    with raises_one_line(r"dt must be a positive finite number"):
        KSEnv(dt=dt)
    with raises_one_line(r"dt must be a positive finite number"):
        GyreEnv(dt=dt)


def test_zero_dt_in_gyre_step_and_ftle():
    p = torch.zeros(2)
    with raises_one_line(r"dt must be a non-zero finite number"):
        gyre_step(p, 0.0, None, 0.1, 0.25, 0.6, 0.0)
    with raises_one_line(r"dt must be positive"):
        ftle_field(0.1, 0.25, 0.6, dt=0.0, nx=5, ny=5)
    with raises_one_line(r"horizon must be a non-zero"):
        ftle_field(0.1, 0.25, 0.6, horizon=0.0, nx=5, ny=5)


# ---------------------------------------------------------------------------------------- devices
@pytest.mark.skipif(torch.cuda.is_available(), reason="a GPU is present")
@pytest.mark.parametrize(
    "factory",
    [lambda: KSSolver(device="cuda"), lambda: KSEnv(device="cuda"), lambda: GyreEnv(device="cuda")],
    ids=["KSSolver", "KSEnv", "GyreEnv"],
)
def test_cuda_without_gpu(factory):
    with raises_one_line(r"requested but no CUDA GPU is available"):
        factory()

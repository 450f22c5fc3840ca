"""The checks a ``system: gym`` env runs on its ranges before any training (``hyperrl/envs/gym_checks.py``).

A physical range stays strictly positive; an end the simulator fails at or goes unstable at under seeded random
actions, or a parameter whose ends give the same trajectory, is refused in one line, by the env and by the CLI;
the probe leaves the env it guards, the global generators, the terminal and the working folder as they were.
"""

from __future__ import annotations

import os
import random
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
import yaml

from hyperrl.envs import make_env
from hyperrl.envs.gym_checks import RangeProbe

ROOT = Path(__file__).resolve().parents[1]
PENDULUM = yaml.safe_load((ROOT / "conf/env/pendulum_param.yaml").read_text())
CHEETAH = yaml.safe_load((ROOT / "conf/env/cheetah_param.yaml").read_text())
SUBPROCESS_ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    "OMP_NUM_THREADS": "1",
}


def user_env(env_id: str, **parameters: dict) -> dict:
    """A user's env yaml with ``parameters``, as in their own conf/env folder."""
    return {"name": "mine", "system": "gym", "env_id": env_id, "parameters": parameters}


def refusal(cfg: dict) -> str:
    with pytest.raises(ValueError) as err:
        make_env(cfg, batch_size=1, seed=0)
    message = str(err.value)
    assert "\n" not in message, message
    return message


# The four refusals of a user's MuJoCo ranges, as the env and the CLI give them.
MUJOCO_CASES = {
    "massless_torso": (
        user_env("HalfCheetah-v5", torso_mass={"range": [0, 2], "scale": "model.body_mass[torso]"}),
        "env.parameters.torso_mass.range=[0, 2]: a physical parameter keeps the sign of a scale's default, 1, "
        "strictly: its low end, 0, makes model.body_mass[torso] 0 (physical: false for a task parameter that may "
        "reach or cross 0)",
    ),
    "huge_gear": (
        user_env("HalfCheetah-v5", gear={"range": [1, 1e6], "scale": "model.actuator_gear[*][0]"}),
        "env.parameters.gear.range=[1, 1e+06]: HalfCheetah-v5 is unstable at its high end, 1e+06, under 250 seeded "
        "random actions: MuJoCo warns mjWARN_BADQACC (Nan, Inf or huge value in QACC at DOF 0. The simulation is "
        "unstable. Time = 0.0100.)",
    ),
    "massless_bodies": (
        user_env("HalfCheetah-v5", mass={"range": [0, 2], "scale": "model.body_mass[*]"}),
        "env.parameters.mass.range=[0, 2]: a physical parameter keeps the sign of a scale's default, 1, strictly: "
        "its low end, 0, makes model.body_mass[*] 0 (physical: false for a task parameter that may reach or cross 0)",
    ),
    "hopper_floor_friction": (
        user_env("Hopper-v5", floor_friction={"range": [0.5, 1.5], "scale": "model.geom_friction[floor][0]"}),
        "env.parameters.floor_friction.range=[0.5, 1.5]: the parameter changes nothing: Hopper-v5 gives the same "
        "observations and rewards at its low and high ends under the same 250 seeded random actions and reset "
        "seeds; MuJoCo takes the larger friction of the two geoms in contact, and in these steps only floor "
        "(friction 0.5 to 1.5) touches foot_geom (friction 2)",
    ),
}


# ---------------------------------------------------------------------------- a physical range stays positive
@pytest.mark.parametrize(
    "parameter, message",
    [
        ({"range": [0.0, 10.0], "attribute": "g"},
         "env.parameters.g.range=[0, 10]: a physical parameter keeps the sign of its default, 10, strictly: its low "
         "end, 0, makes g 0 (physical: false"),
        ({"range": [-1.0, 10.0], "attribute": "g"},
         "env.parameters.g.range=[-1, 10]: a physical parameter keeps the sign of its default, 10, strictly: its low "
         "end, -1, flips the sign of g"),
    ],
)  # fmt: skip
def test_a_physical_range_stays_strictly_positive(parameter, message):
    assert refusal(user_env("Pendulum-v1", g=parameter)).startswith(message)


def test_a_fixed_value_is_no_parameter_that_changes_nothing():
    env = make_env({**PENDULUM, "m_range": [1.0, 1.0]}, batch_size=1, seed=0)
    assert env.m_range == (1.0, 1.0)


def test_a_task_parameter_may_reach_zero():
    cfg = user_env("Pendulum-v1", g={"range": [0.0, 10.0], "attribute": "g", "physical": False})
    env = make_env(cfg, batch_size=1, seed=0)
    assert env.g_range == (0.0, 10.0) and env.physical_params == ()


# ---------------------------------------------------------------------------- the probe's refusals
@pytest.mark.parametrize("case", sorted(MUJOCO_CASES))
def test_a_mujoco_range_the_simulator_cannot_run_or_ignores_is_one_line(case):
    pytest.importorskip("mujoco")
    cfg, message = MUJOCO_CASES[case]
    assert refusal(cfg) == message


def test_a_massless_moving_body_is_refused_as_mujocos_compiler_would_even_as_a_task_parameter():
    pytest.importorskip("mujoco")
    cfg = user_env("HalfCheetah-v5", m={"range": [0, 2], "scale": "model.body_mass[torso]", "physical": False})
    assert refusal(cfg) == (
        "env.parameters.m.range=[0, 2]: HalfCheetah-v5 fails at its low end, 0: MuJoCo's compiler refuses such a "
        "model: mass and inertia of moving bodies must be larger than mjMINVAL (torso)"
    )


def test_a_parameter_that_changes_nothing_is_refused_beside_others_that_act():
    """Pendulum clips its speed at max_speed, 8: a limit of 50 to 100 is never reached under random actions."""
    cfg = {**PENDULUM, "parameters": {**PENDULUM["parameters"], "s": {"range": [50, 100], "attribute": "max_speed"}}}
    assert refusal(cfg) == (
        "env.parameters.s.range=[50, 100]: the parameter changes nothing: Pendulum-v1 gives the same observations "
        "and rewards at its low and high ends under the same 250 seeded random actions and reset seeds: nothing "
        "the env returns reads it in these steps"
    )


def test_a_scale_of_zero_entries_changes_nothing():
    pytest.importorskip("mujoco")
    cfg = user_env("HalfCheetah-v5", w={"range": [0.5, 2], "scale": "model.body_mass[world]"})
    assert refusal(cfg).endswith("the entries of model.body_mass[world] are 0 in the model, and a scale leaves 0 at 0")


def test_a_corner_that_fails_only_as_a_whole_names_every_value():
    """Each end alone runs; the low ends together divide by zero."""

    def apply(env, values):
        if values[0] < 1 and values[1] < 1:
            raise ZeroDivisionError("both small")
        env.unwrapped.m, env.unwrapped.l = values

    import gymnasium as gym

    probe = RangeProbe("Pendulum-v1", {"m": (0.5, 2.0), "l": (0.5, 2.0)}, lambda: gym.make("Pendulum-v1"), apply,
                       np.zeros((250, 1), dtype=np.float32))  # fmt: skip
    with pytest.raises(ValueError) as err:
        probe.check()
    assert str(err.value) == (
        "env.parameters: Pendulum-v1 fails at the low ends of the ranges (m=0.5, l=0.5), under 250 seeded random "
        "actions: ZeroDivisionError: both small"
    )


# ---------------------------------------------------------------------------- the probe leaves everything alone
def test_mujoco_warnings_reach_neither_the_terminal_nor_the_working_folder(tmp_path, monkeypatch, capfd):
    pytest.importorskip("mujoco")
    monkeypatch.chdir(tmp_path)
    refusal(MUJOCO_CASES["huge_gear"][0])
    out, err = capfd.readouterr()  # the file descriptors: MuJoCo's C handler prints there
    assert (out, err) == ("", "") and list(tmp_path.iterdir()) == []


def test_the_probe_restores_the_global_generators_a_users_setter_draws_from():
    import gymnasium as gym

    def apply(env, values):  # a user's setter that draws from the global generators
        env.unwrapped.m = values[0] + 0 * (random.random() + np.random.rand() + float(torch.rand(1)))

    def draws() -> tuple[float, float, float]:
        return random.random(), float(np.random.rand()), float(torch.rand(1))

    random.seed(0), np.random.seed(0), torch.manual_seed(0)
    before = draws()
    random.seed(0), np.random.seed(0), torch.manual_seed(0)
    RangeProbe("Pendulum-v1", {"m": (0.5, 2.0)}, lambda: gym.make("Pendulum-v1"), apply, np.ones((250, 1))).check()
    assert draws() == before


@pytest.mark.parametrize("cfg", [PENDULUM, CHEETAH], ids=["pendulum", "cheetah"])
def test_the_probe_changes_nothing_of_the_env_nor_of_the_global_generators(cfg, monkeypatch):
    if cfg is CHEETAH:
        pytest.importorskip("mujoco")

    def rollout():
        torch.manual_seed(0)  # the random actions'
        env = make_env({**cfg, "max_steps": 15}, batch_size=2, seed=1)
        return env.rollout(32, break_when_any_done=False)  # a reset in the middle

    checked = rollout()
    monkeypatch.setattr(RangeProbe, "check", lambda self: None)
    unchecked = rollout()
    assert (checked == unchecked).all()


# ---------------------------------------------------------------------------- the CLI
@pytest.mark.parametrize(
    "case", [c if c == "huge_gear" else pytest.param(c, marks=pytest.mark.slow) for c in sorted(MUJOCO_CASES)]
)  # ~10 s each, mostly imports: one in the default run, all four with -m slow
def test_train_refuses_a_users_mujoco_range_in_one_line_and_leaves_the_folder_empty(tmp_path, case):
    pytest.importorskip("mujoco")
    cfg, message = MUJOCO_CASES[case]
    (tmp_path / "conf" / "env").mkdir(parents=True)
    (tmp_path / "conf" / "env" / "mine.yaml").write_text(yaml.safe_dump(cfg, sort_keys=False))
    work = tmp_path / "work"
    work.mkdir()
    command = [sys.executable, str(ROOT / "train.py"), "--config-dir", str(tmp_path / "conf"), "env=mine",
               "protocol=smoke"]  # fmt: skip
    proc = subprocess.run(command, cwd=work, env=SUBPROCESS_ENV, capture_output=True, text=True, timeout=300)
    assert (proc.returncode, proc.stdout, proc.stderr) == (2, "", f"error: {message}\n")
    assert list(work.iterdir()) == []

"""Any gymnasium env with parameters (``system: gym``): the env, its bad input, MuJoCo physics, and the commands.

The user's own env is ``tests/gym_toy_cart.py``, reached by import path as a user's package would be.
"""

from __future__ import annotations

import csv
import json
import math
import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch
import yaml
from smoke_config import ROOT, make_cfg
from tensordict import TensorDict
from torchrl.envs.utils import check_env_specs

from hyperrl.envs import make_env, resolve_system
from hyperrl.envs.gym_appliers import mujoco_warnings_logged
from hyperrl.envs.gym_param import SEED_LIMIT, GymParamEnv
from hyperrl.training.config_schema import check_env_config
from hyperrl.training.train import train

HERE = Path(__file__).resolve().parent
PENDULUM = yaml.safe_load((ROOT / "conf/env/pendulum_param.yaml").read_text())
CHEETAH = yaml.safe_load((ROOT / "conf/env/cheetah_param.yaml").read_text())
TOY = {
    "name": "toy_cart",
    "system": "gym",
    "env_id": "gym_toy_cart:ToyCart-v0",
    "wrapper": "gym_toy_cart.TargetReward",
    "parameters": {
        "mass": {"range": [0.5, 2.0], "attribute": "mass"},
        "drag": {"range": [0.0, 1.0], "setter": "gym_toy_cart.set_drag"},
        "target": {"range": [-1.0, 1.0], "attribute": "target", "physical": False},
    },
    "max_steps": 20,
}
# Every agent that learns from a replay buffer; SHAC and DAgger need a transition (tests/test_shac.py, test_dagger.py).
AGENTS = sorted(
    p.stem
    for p in (ROOT / "conf/agent").glob("*.yaml")
    if not {"algorithm: shac", "algorithm: dagger"} & set(p.read_text().splitlines())
)
QUIET = ["protocol=smoke", "logger.wandb.mode=disabled", "logger.progress=false", "device=cpu"]
SUBPROCESS_ENV = {
    **os.environ,
    "PYTHONPATH": os.pathsep.join([str(ROOT), str(HERE), os.environ.get("PYTHONPATH", "")]),
    "OMP_NUM_THREADS": "1",
}


def pendulum(batch: int = 4, seed: int = 0, **overrides) -> GymParamEnv:
    return make_env({**PENDULUM, "max_steps": 20, **overrides}, batch_size=batch, seed=seed)  # type: ignore[return-value]


def steps(env: GymParamEnv, td: TensorDict, actions: torch.Tensor) -> torch.Tensor:
    """The observations after each of ``actions`` ``(T, *batch, action_dim)``, from ``td`` (a reset's output)."""
    observations = []
    for action in actions:
        td = env.step(td.set("action", action))["next"]
        observations.append(td["observation"])
    return torch.stack(observations)


# ---------------------------------------------------------------------------- the env
def test_system_gym_names_the_env_and_its_yaml_is_checked_against_its_constructor():
    assert resolve_system("gym") is GymParamEnv
    check_env_config(PENDULUM)
    check_env_config(CHEETAH)
    bad = {**PENDULUM, "parameters": {"m": {"range": [0.5, "x"], "attribute": "m"}}}
    with pytest.raises(ValueError, match=r"^env.parameters.m.range\[1\]=x: expected a number \(float\)"):
        check_env_config(bad)
    with pytest.raises(ValueError, match="^unknown key env.parameters.m.atribute; known keys of env.parameters.m"):
        check_env_config({**PENDULUM, "parameters": {"m": {"range": [0.5, 2.0], "atribute": "m"}}})
    with pytest.raises(ValueError, match="^env.env_idd: unknown key; GymParamEnv takes env_id, parameters"):
        check_env_config({**PENDULUM, "env_idd": "Pendulum-v1"})


def test_pendulum_specs_dtypes_and_episode_ends():
    env = pendulum(batch=3)
    check_env_specs(env)
    assert env.param_names == ("m", "l") and env.physical_params == ("m", "l")
    assert (env.m_range, env.l_range, env.obs_dim, env.action_dim) == ((0.5, 2.0), (0.5, 2.0), 3, 1)
    rollout = env.rollout(20, break_when_any_done=False)
    assert rollout["observation"].dtype == torch.float32 and rollout["params"].dtype == torch.float32
    params = rollout["params"]
    assert ((params >= 0.5) & (params <= 2.0)).all() and (params == params[:, :1]).all()  # one mu per episode
    truncated, terminated = rollout["next", "truncated"].squeeze(-1), rollout["next", "terminated"].squeeze(-1)
    assert truncated[:, -1].all() and not truncated[:, :-1].any() and not terminated.any()
    assert torch.allclose(rollout["next", "reward"], -rollout["next", "state_cost"])  # no control cost in its info
    for row, instance in enumerate(env.instances):  # each row's instance runs with its own mu
        assert instance.unwrapped.m == pytest.approx(float(params[row, 0, 0]))
        assert instance.unwrapped.l == pytest.approx(float(params[row, 0, 1]))


def test_the_attributes_change_the_pendulum_physics():
    """One step from the same start against Pendulum's own equation, for two masses and lengths."""
    env = pendulum(batch=2)
    start = TensorDict({"params": torch.tensor([[0.5, 0.8], [2.0, 1.6]]), "state": torch.tensor([[7.0], [7.0]])}, [2])
    td = env.reset(start)
    assert torch.equal(td["observation"][0], td["observation"][1])  # the same seed: the same start
    th, thdot = (float(v) for v in env.instances[0].unwrapped.state)
    after = steps(env, td, torch.full((1, 2, 1), 0.5))[0]  # torque 0.5 * 2 = 1
    for row, (m, length) in enumerate(((0.5, 0.8), (2.0, 1.6))):
        new_thdot = np.clip(thdot + (3 * 10.0 / (2 * length) * math.sin(th) + 3.0 / (m * length**2)) * 0.05, -8, 8)
        assert float(after[row, 2]) == pytest.approx(new_thdot, rel=1e-5)
    assert not torch.allclose(after[0], after[1])


def test_actions_are_scaled_from_minus_one_one_to_the_box():
    env = pendulum(batch=3)
    td = env.reset()
    env.step(td.set("action", torch.tensor([[-1.0], [0.0], [1.0]])))
    assert [float(i.unwrapped.last_u) for i in env.instances] == [-2.0, 0.0, 2.0]  # Pendulum's Box is [-2, 2]


def test_per_row_seeds_partial_resets_and_replays():
    env = pendulum(batch=4)
    td = env.reset()
    params = env._params.clone()
    actions = torch.rand(5, 4, 1) * 2 - 1
    first = steps(env, td, actions)
    mask = torch.tensor([True, False, True, False])
    env.reset(TensorDict({"_reset": mask[:, None]}, [4]))
    assert (env._params[~mask] == params[~mask]).all() and (env._params[mask] != params[mask]).all()
    assert torch.equal(env._obs[~mask], first[-1][~mask])  # the other rows kept their state
    # reset(td) with the params and seeds of the first episodes replays them exactly, in a fresh env too.
    seeds = torch.tensor([[11.0], [12.0], [11.0], [13.0]])
    start = TensorDict({"params": params, "state": seeds}, [4])
    replay = [steps(e, e.reset(start.clone()), actions) for e in (env, pendulum(batch=4, seed=99))]
    assert torch.equal(replay[0], replay[1])
    same_seed = pendulum(batch=4).reset(TensorDict({"params": params[[0, 0, 0, 0]], "state": seeds}, [4]))
    assert torch.equal(same_seed["observation"][0], same_seed["observation"][2])
    with pytest.raises(ValueError, match="'state' holds reset seeds, integers in"):
        env.reset(TensorDict({"params": params, "state": torch.full((4, 1), 0.5)}, [4]))


def test_a_resets_output_carries_its_seed_as_state_and_replays_its_episode():
    env = pendulum(batch=3)
    start = env.reset()
    seeds = start["state"]
    assert seeds.shape == (3, 1) and ((seeds >= 0) & (seeds < SEED_LIMIT) & (seeds == seeds.round())).all()
    actions = torch.rand(20, 3, 1, generator=torch.Generator().manual_seed(1)) * 2 - 1
    first, again, fresh = (steps(e, e.reset(start.clone()), actions) for e in (env, env, pendulum(batch=3, seed=7)))
    assert torch.equal(first, again) and torch.equal(first, fresh)
    rollout = env.rollout(40, break_when_any_done=False)  # the state rides along; a new seed at the next episode
    state = rollout["state"][..., 0]
    assert (state[:, :20] == state[:, :1]).all() and (state[:, 20:] == state[:, 20:21]).all()
    assert (state[:, 0] != state[:, 20]).all()
    assert torch.equal(rollout["next", "state"][:, :19], rollout["state"][:, 1:20])


def test_a_torch_policy_whose_action_keeps_its_graph_rolls_out():
    from tensordict.nn import TensorDictModule

    class Actor(torch.nn.Module):
        def __init__(self, env: GymParamEnv) -> None:
            super().__init__()
            self.linear = torch.nn.Linear(env.obs_dim + env.params_dim, env.action_dim)

        def forward(self, observation: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
            return torch.tanh(self.linear(torch.cat([observation, params], dim=-1)))

    env = make_env({**PENDULUM, "max_steps": 8}, batch_size=2, seed=0)
    policy = TensorDictModule(Actor(env), in_keys=["observation", "params"], out_keys=["action"])
    rollout = env.rollout(env.max_steps, policy)
    assert rollout["action"].requires_grad and rollout["next", "reward"].shape == (2, 8, 1)


def test_the_seed_alone_fixes_every_episode():
    rollouts = []
    for _ in range(2):
        env = pendulum(batch=3, seed=3)
        torch.manual_seed(0)  # the random actions' generator
        rollouts.append(env.rollout(40, break_when_any_done=False))  # two episodes: a reset in the middle
    first, second = rollouts
    assert torch.equal(first["next", "observation"], second["next", "observation"])
    assert torch.equal(first["params"], second["params"]) and not torch.equal(
        first["params"][:, 0], first["params"][:, -1]
    )
    assert not torch.equal(first["params"], pendulum(batch=3, seed=4).reset()["params"])


def test_shared_starts_give_every_cell_the_same_seeds():
    env = pendulum(batch=6)
    grid = torch.full((3, 2, 2), math.nan)
    grid[..., 0] = torch.tensor([0.5, 1.0, 2.0])[:, None]
    starts = env.shared_starts(grid)
    assert (starts["state"] == starts["state"][:1]).all() and (
        starts["params"][..., 1] == starts["params"][:1, :, 1]
    ).all()
    assert (starts["state"] >= 0).all() and (starts["state"] < SEED_LIMIT).all()
    td = env.reset(starts.reshape(-1))
    observations = td["observation"].reshape(3, 2, 3)
    assert torch.equal(observations[0], observations[2])  # Pendulum's start does not depend on m


def test_terminated_and_truncated_stay_apart_and_a_wrapper_reads_a_task_parameter(monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))
    env = make_env(TOY, batch_size=2, seed=0)
    check_env_specs(env)
    assert env.physical_params == ("mass", "drag") and env.param_names == ("mass", "drag", "target")
    start = TensorDict({"params": torch.tensor([[0.5, 0.0, 1.0], [2.0, 1.0, -1.0]]), "state": torch.zeros(2, 1)}, [2])
    push = torch.tensor([[1.0], [0.0]])  # full force on the first cart, none on the second
    rollout = env.rollout(20, policy=lambda td: td.set("action", push), auto_reset=False,
                          tensordict=env.reset(start), break_when_any_done=False)  # fmt: skip
    terminated, truncated = (rollout["next", key].squeeze(-1) for key in ("terminated", "truncated"))
    light = int(terminated[0].nonzero()[0])  # the light cart hits the wall at full force
    assert 0 < light < 19 and not truncated[0, light]
    assert truncated[1, -1] and not terminated[1].any()  # the unpushed one runs out of time
    cart = env.instances[1].unwrapped
    assert (cart.mass, cart.drag, env.instances[1].get_wrapper_attr("target")) == (2.0, 1.0, -1.0)
    x = rollout["next", "observation"][1, :, 0]
    assert torch.allclose(rollout["next", "reward"][1, :, 0], -((x + 1.0) ** 2), atol=1e-5)  # the target's reward


@pytest.mark.parametrize(
    "overrides, message",
    [
        ({"env_id": "Pendulm-v1"}, "env.env_id=Pendulm-v1: cannot make it: Environment `Pendulm` doesn't exist"),
        ({"env_id": "CartPole-v1", "parameters": {"m": {"range": [0.5, 2], "attribute": "masspole"}}},
         "env.env_id=CartPole-v1: its action space is Discrete(2), not a Box"),
        ({"parameters": {"m": {"range": [0.5, 2], "attribute": "mass"}}},
         "env.parameters.m: Pendulum-v1 has no attribute 'mass' (on env.unwrapped or a wrapper); its numeric "
         "attributes: dt, g, l, m, max_speed, max_torque"),
        ({"parameters": {"m": {"range": [-1.0, 2], "attribute": "m"}}},
         "env.parameters.m.range=[-1, 2]: a physical parameter keeps the sign of its default, 1"),
        ({"parameters": {"m": {"range": [0.0, 2], "attribute": "m"}}},
         "env.parameters.m.range=[0, 2]: a physical parameter keeps the sign of its default, 1, strictly: its low "
         "end, 0, makes m 0 (physical: false for a task parameter that may reach or cross 0)"),
        ({"parameters": {"m": {"range": [0.0, 2], "attribute": "m", "physical": False}}},
         "env.parameters.m.range=[0, 2]: Pendulum-v1 fails at its low end, 0, under 250 seeded random actions: "
         "ZeroDivisionError: float division by zero"),
        ({"parameters": {**PENDULUM["parameters"], "m": {"range": [0.0, 2], "attribute": "m", "physical": False}}},
         "env.parameters.m.range=[0, 2]: Pendulum-v1 fails at its low end, 0 (the others at mid-range), under 250 "
         "seeded random actions: ZeroDivisionError"),
        ({"parameters": {"m": {"range": [0.5, 2]}}},
         "env.parameters.m: give exactly one of attribute, scale or setter, got none"),
        ({"parameters": {"m": {"range": [0.5, 2], "attribute": "m", "scale": "model.body_mass[0]"}}},
         "env.parameters.m: give exactly one of attribute, scale or setter, got attribute, scale"),
        ({"parameters": {"m": {"range": [2, 0.5], "attribute": "m"}}}, "env: parameters.m.range is reversed"),
        ({"parameters": {"m": {"range": [0.5, 2], "scale": "model.body_mass[torso]"}}},
         "env.parameters.m.scale=model.body_mass[torso]: the env has no MuJoCo model"),
        ({"parameters": {"m": {"range": [0.5, 2], "setter": "nowhere.set"}}},
         "env.parameters.m.setter: cannot import 'nowhere'"),
        ({"parameters": {}}, "env.parameters: give at least one parameter"),
        ({"wrapper": "nowhere.Wrap"}, "env.wrapper: cannot import 'nowhere'"),
        ({"m_rnge": [0.5, 1.0]}, "env.m_rnge: unknown key; GymParamEnv takes env_id, parameters"),
    ],
)  # fmt: skip
def test_bad_input_is_one_line(overrides, message):
    with pytest.raises(ValueError) as err:
        make_env({**PENDULUM, **overrides}, batch_size=2, seed=0)
    assert str(err.value).startswith(message) and "\n" not in str(err.value), str(err.value)


def test_a_setter_that_refuses_a_value_is_one_line(monkeypatch):
    monkeypatch.syspath_prepend(str(HERE))
    bad = {
        **TOY,
        "parameters": {**TOY["parameters"], "drag": {"range": [-1.0, 1.0], "setter": "gym_toy_cart.set_drag"}},
    }
    with pytest.raises(ValueError, match=r"^env.parameters.drag.range=\[-1, 1\]: .* fails at its low end, -1 .*: "
                                         r"ValueError: drag must be >= 0, got -1.0$"):  # fmt: skip
        make_env(bad, batch_size=1, seed=0)


def test_a_range_keyword_overrides_a_parameter_range_as_the_estimation_widens_it():
    from hyperrl.estimation import widened_config

    env = make_env(widened_config(PENDULUM, 0.25), batch_size=2, seed=0)
    assert env.m_range == (0.125, 2.375) and env.parameter_specs["m"].range == [0.125, 2.375]


# ---------------------------------------------------------------------------- MuJoCo
def cheetah(batch: int, **overrides) -> GymParamEnv:
    pytest.importorskip("mujoco")
    return make_env({**CHEETAH, "max_steps": 30, **overrides}, batch_size=batch, seed=0)  # type: ignore[return-value]


def test_mujoco_scales_change_the_simulated_physics():
    """Scale 1 is gymnasium's own HalfCheetah step for step; other masses and frictions move it otherwise."""
    env = cheetah(batch=4)
    check_env_specs(env)
    torso = env.instances[0].unwrapped.model.body("torso").id
    mu = torch.tensor([[1.0, 1.0], [2.0, 1.0], [1.0, 0.5], [1.0, 1.0]])
    start = TensorDict({"params": mu, "state": torch.full((4, 1), 5.0)}, [4])
    actions = torch.rand(30, 1, 6, generator=torch.Generator().manual_seed(0)).expand(30, 4, 6) * 2 - 1  # per row
    observations = steps(env, env.reset(start), actions)
    with mujoco_warnings_logged():  # not into MUJOCO_LOG.TXT of the working folder
        plain = gym.make("HalfCheetah-v5")
    plain.reset(seed=5)
    reference = np.stack([plain.step(a[0].numpy())[0] for a in actions])
    np.testing.assert_allclose(observations[:, 0].numpy(), reference, rtol=1e-5, atol=1e-5)
    heavier, slipperier = ((observations[:, row] - observations[:, 0]).abs().max() for row in (1, 2))
    assert heavier > 0.1 and slipperier > 0.01
    model = env.instances[1].unwrapped.model
    assert model.body_mass[torso] == pytest.approx(2 * plain.unwrapped.model.body_mass[torso])
    assert model.body_subtreemass[0] == pytest.approx(model.body_mass.sum())  # derived constants follow
    # A row reset with scale 1 again is the plain cheetah again: scales never compound.
    again = steps(env, env.reset(TensorDict({"params": mu[[0, 0, 0, 0]], "state": start["state"]}, [4])), actions)
    np.testing.assert_allclose(again[:, 1].numpy(), reference, rtol=1e-5, atol=1e-5)
    rollout = env.rollout(5)
    assert torch.allclose(rollout["next", "reward"], -(rollout["next", "state_cost"] + rollout["next", "action_cost"]))
    assert (rollout["next", "action_cost"] > 0).all()  # HalfCheetah's control cost


@pytest.mark.parametrize(
    "parameters, message",
    [
        ({"torso_mass": {"range": [0.5, 2.0], "scale": "model.body_mass[torsoo]"}},
         "env.parameters.torso_mass.scale=model.body_mass[torsoo]: the model has no body named 'torsoo'; its body "
         "names: world, torso, bthigh"),
        ({"torso_mass": {"range": [-0.5, 2.0], "scale": "model.body_mass[torso]"}},
         "env.parameters.torso_mass.range=[-0.5, 2]: a physical parameter keeps the sign of a scale's default, 1"),
        ({"f": {"range": [0.5, 2.0], "scale": "model.geom_fricton[*][0]"}},
         "env.parameters.f.scale=model.geom_fricton[*][0]: the MuJoCo model has no field geom_fricton; did you mean "
         "geom_friction"),
        ({"f": {"range": [0.5, 2.0], "scale": "model.geom_friction[*][3]"}},
         "env.parameters.f.scale=model.geom_friction[*][3]: [3] must be an index below 3 or *"),
        ({"f": {"range": [0.5, 2.0], "scale": "body_mass[torso]"}},
         "env.parameters.f.scale=body_mass[torso]: expected model.<field>"),
    ],
)  # fmt: skip
def test_mujoco_bad_input_is_one_line(parameters, message):
    with pytest.raises(ValueError) as err:
        cheetah(batch=1, parameters=parameters)
    assert str(err.value).startswith(message) and "\n" not in str(err.value), str(err.value)


def test_mujoco_joint_and_option_fields():
    env = cheetah(batch=1, parameters={
        "damping": {"range": [0.5, 2.0], "scale": "model.dof_damping[bthigh]"},
        "gravity": {"range": [0.5, 1.5], "scale": "model.opt.gravity[2]"},
    })  # fmt: skip
    env.reset(TensorDict({"params": torch.tensor([[2.0, 0.5]])}, [1]))
    with mujoco_warnings_logged():
        model, plain = env.instances[0].unwrapped.model, gym.make("HalfCheetah-v5").unwrapped.model
    dof = model.jnt_dofadr[model.joint("bthigh").id]
    assert model.dof_damping[dof] == pytest.approx(2 * plain.dof_damping[dof])
    assert model.opt.gravity[2] == pytest.approx(0.5 * plain.opt.gravity[2])


# ---------------------------------------------------------------------------- the commands
@pytest.fixture(scope="module")
def pendulum_run(tmp_path_factory) -> Path:
    run_dir = tmp_path_factory.mktemp("gym") / "pendulum_param" / "hyperl"
    summary = train(make_cfg("env=pendulum_param", "agent=hyperl"), run_dir)
    assert math.isfinite(summary["final_eval_return"])
    return run_dir


@pytest.mark.parametrize("agent", [a for a in AGENTS if a != "hyperl"])  # hyperl: pendulum_run
def test_every_agent_trains_on_pendulum_param(tmp_path, agent):
    summary = train(make_cfg("env=pendulum_param", f"agent={agent}"), tmp_path)
    assert summary["episodes"] >= 6 and math.isfinite(summary["final_eval_return"])
    with open(tmp_path / "metrics.csv") as fh:
        assert len(list(csv.DictReader(fh))) == summary["episodes"]


def test_evaluate_maps_over_the_first_two_parameters_and_the_report_reads_the_run(pendulum_run, tmp_path):
    from hyperrl.evaluate import main as evaluate
    from hyperrl.report.command import main as report

    out = tmp_path / "eval"
    argv = [str(pendulum_run), "--out", str(out), "--cells", "2", "--episodes-per-cell", "2", "--no-rollouts"]
    assert evaluate(argv) == 0
    with open(out / "generalization.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert {(float(r["m"]), float(r["l"])) for r in rows} == {(m, length) for m in (0.5, 2.0) for length in (0.5, 2.0)}
    assert all(r["in_training_range"] == "True" for r in rows)
    assert report([str(pendulum_run.parent), "--out", str(tmp_path / "report")]) == 0
    assert "pendulum_param" in (tmp_path / "report" / "results.csv").read_text()


def test_robustness_measures_noisy_and_nominal_mu(pendulum_run, tmp_path):
    from hyperrl.estimation.command import main

    args = ["--out", str(tmp_path), "--episodes", "4", "--max-steps", "12", "--sigmas", "0", "0.1"]
    assert main(["robustness", str(pendulum_run), *args]) == 0
    with open(tmp_path / "robustness.csv") as fh:
        sources = {row["params_source"] for row in csv.DictReader(fh)}
    assert sources == {"true", "noisy:0.1", "nominal"}


def one_error_line(capsys, function, argv) -> str:
    with pytest.raises(SystemExit) as exit_:
        function(argv)
    lines = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(lines) == 1, lines
    return lines[0]


def test_mpc_and_sysid_say_in_one_line_that_the_env_has_no_differentiable_model(pendulum_run, tmp_path, capsys):
    from hyperrl.control.command import main as control
    from hyperrl.evaluate import main as evaluate

    line = one_error_line(capsys, control, [str(pendulum_run), "--episodes", "1", "--out", str(tmp_path / "oc")])
    assert line.startswith("error: gym has no "), line  # no planning model: no transition to plan through
    line = one_error_line(capsys, evaluate, [str(pendulum_run), "--out", str(tmp_path / "ev"), "--params", "sysid"])
    assert line.startswith("error: --params: gym has no identification problem"), line
    assert not (tmp_path / "oc").exists() and not (tmp_path / "ev").exists()


@pytest.mark.parametrize(
    "override, message",
    [
        ("env.env_id=Pendulm-v1", "env.env_id=Pendulm-v1: cannot make it: Environment `Pendulm` doesn't exist"),
        ("env.parameters.m.range=[-1,2]", "env.parameters.m.range=[-1, 2]: a physical parameter keeps the sign"),
        ("env.parameters.m.attribute=mass", "env.parameters.m: Pendulum-v1 has no attribute 'mass'"),
        ("env.parameters.m.range=[0.5,x]", "env.parameters.m.range[1]=x: expected a number (float)"),
    ],
)
def test_train_refuses_bad_input_in_one_line_before_any_work(override, message):
    sys.path.insert(0, str(ROOT))
    from hyperrl.common.errors import ConfigError
    from hyperrl.training.preflight import preflight

    with pytest.raises(ConfigError) as err:
        preflight(["env=pendulum_param", "agent=hyperl", *QUIET, override])
    assert str(err.value).startswith(message) and "\n" not in str(err.value), str(err.value)


def test_the_cheetah_smoke_run(tmp_path):
    pytest.importorskip("mujoco")
    summary = train(make_cfg("env=cheetah_param", "agent=hyperl"), tmp_path)
    assert math.isfinite(summary["final_eval_return"])


def test_a_users_own_gymnasium_env_trains_and_maps_through_config_dir(tmp_path):
    """The user's env (tests/gym_toy_cart.py) and their env yaml in their own conf folder; no library change.

    Two commands in subprocesses, as a user runs them: 15 s beside a study on a 2-core CPU.
    """
    conf = tmp_path / "my_conf" / "env"
    conf.mkdir(parents=True)
    (conf / "toy_cart.yaml").write_text(yaml.safe_dump(TOY, sort_keys=False))
    run_dir = tmp_path / "runs" / "toy_cart" / "hyperl"
    command = [sys.executable, str(ROOT / "train.py"), "--config-dir", str(tmp_path / "my_conf"), "env=toy_cart",
               "agent=hyperl", *QUIET, f"hydra.run.dir={run_dir}"]  # fmt: skip
    proc = subprocess.run(command, cwd=tmp_path, env=SUBPROCESS_ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    out = tmp_path / "eval"
    command = [sys.executable, "-m", "hyperrl.evaluate", str(run_dir), "--out", str(out), "--cells", "2",
               "--episodes-per-cell", "2"]  # fmt: skip
    proc = subprocess.run(command, cwd=tmp_path, env=SUBPROCESS_ENV, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    with open(out / "generalization.csv") as fh:
        rows = list(csv.DictReader(fh))
    assert (
        len(rows) == 4
        and {float(r["mass"]) for r in rows} == {0.5, 2.0}
        and {float(r["drag"]) for r in rows}
        == {
            0.0,
            1.0,
        }
    )
    assert all(r["in_training_range"] == "True" for r in rows)
    assert json.loads((out / "evaluation.json").read_text())["axes"][0] == {"name": "mass", "low": 0.5, "high": 2.0}
    assert (out / "maps" / "toy_cart_hyperl_seed0.png").exists()

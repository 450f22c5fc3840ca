"""Systems by import path, and what the library knows about a system read from its class."""

from __future__ import annotations

import pytest

from hyperrl.control import DEFAULT_MPC, planning_model
from hyperrl.control.core import default_mpc
from hyperrl.envs import SYSTEMS, GyreEnv, KSEnv, ParametricEnv, make_env, resolve_system
from hyperrl.evaluation.maps import DEFAULT_AXES, DEFAULT_EPISODES_PER_CELL, GridAxis, map_axes


class FixedGyre(GyreEnv):
    """A user's subclass: no short name, no map axes, no planning model (the gyre's transition, inherited)."""

    system_name = None
    map_axes = None
    planning_model = None


def test_short_names_come_from_the_classes_and_paths_import_any_subclass():
    assert SYSTEMS == {"ks": KSEnv, "gyre": GyreEnv}
    assert resolve_system("hyperrl.envs.gyre.GyreEnv") is GyreEnv
    assert resolve_system(f"{__name__}.FixedGyre") is FixedGyre
    env = make_env({"system": f"{__name__}.FixedGyre", "A_range": [0.2, 0.2]}, batch_size=2, seed=0)
    assert isinstance(env, FixedGyre) and float(env.reset()["params"][0, 2]) == pytest.approx(0.2)


@pytest.mark.parametrize(
    "system, message",
    [
        ("nope", "unknown env system 'nope'; choose one of ['gym', 'gyre', 'ks'] or the import path"),
        ("no_such_package.Env", "cannot import 'no_such_package' for 'no_such_package.Env'"),
        ("hyperrl.envs.NoSuchEnv", "module 'hyperrl.envs' has no 'NoSuchEnv'"),
        ("hyperrl.envs.make_env", "env system 'hyperrl.envs.make_env' is not a subclass of hyperrl.envs.ParametricEnv"),
        ("torch.nn.Linear", "env system 'torch.nn.Linear' is not a subclass"),
    ],
)
def test_a_bad_system_is_one_line(system, message):
    with pytest.raises(ValueError) as err:
        resolve_system(system)
    assert str(err.value).startswith(message) and "\n" not in str(err.value)


def test_an_unknown_key_names_the_constructor_keywords():
    with pytest.raises(ValueError, match=r"^env.nu_rnge: unknown key; KSEnv takes nu_range, y_ref_range, "):
        make_env({"system": "ks", "nu_rnge": [0, 0]}, batch_size=1, seed=0)


def test_the_defaults_read_from_the_classes_are_the_published_ones():
    # The values the committed generalization maps (docs/results/cpu-quick/evaluation) were made with.
    assert DEFAULT_AXES == {
        "ks": (GridAxis("nu", -0.5, 0.5), GridAxis("y_ref", -4.0, 4.0)),
        "gyre": (GridAxis("A", 0.05, 0.6), GridAxis("omega", 0.3, 4.5)),
    }
    assert DEFAULT_EPISODES_PER_CELL == {"ks": 16, "gyre": 32}
    assert KSEnv.physical_params == ("nu",) and GyreEnv.physical_params == ("A", "omega")
    assert ParametricEnv.physical_params == () and ParametricEnv.planning_model is None
    assert DEFAULT_MPC["ks"].horizon == 40 and DEFAULT_MPC["gyre"].candidates == 1024


class PlainKS(KSEnv):
    system_name = None
    map_axes = None


def test_a_class_without_map_axes_maps_its_first_two_parameters_over_their_training_ranges():
    axes = map_axes({"system": f"{__name__}.PlainKS", "nu_range": [0.1, 0.2], "burn_in": 0.0})
    assert axes == (GridAxis("y_ref", -3.0, 3.0), GridAxis("nu", 0.1, 0.2))
    with pytest.raises(ValueError, match="FixedGyre declares no map_axes and has no x_target_range to map over"):
        map_axes({"system": f"{__name__}.FixedGyre"})


def test_a_class_without_a_planning_model_is_planned_through_its_transition():
    assert type(planning_model(FixedGyre(batch_size=[1], seed=0))).__name__ == "TransitionModel"
    assert default_mpc(FixedGyre).candidates == 0  # the generic gradient MPC
    assert type(planning_model(GyreEnv(batch_size=[1], seed=0))).__name__ == "GyreModel"


class NoTransitionGyre(FixedGyre):
    transition = ParametricEnv.transition


def test_a_class_without_a_transition_says_so():
    env = NoTransitionGyre(batch_size=[1], seed=0)
    with pytest.raises(ValueError, match=r"NoTransitionGyre has no transition to plan through$"):
        planning_model(env)
    with pytest.raises(ValueError, match="has no transition"):
        default_mpc(NoTransitionGyre)

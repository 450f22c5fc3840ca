"""How a parameter's value reaches a gymnasium simulator: an attribute, a scaled MuJoCo model field, a setter.

Each applier is built once from a parameter's spec and checked against one instance of the env (the first
row of :class:`~hyperrl.envs.gym_param.GymParamEnv`), so that a misspelt attribute, body or field name is
a one-line ``ValueError`` before anything runs; it then writes a row's values into that row's instance before
each of its resets.

Example:
    >>> import gymnasium as gym
    >>> pendulum = gym.make("Pendulum-v1")
    >>> mass = AttributeApplier("m", "m")
    >>> mass.bind(pendulum, "Pendulum-v1")
    1.0
    >>> mass.apply(pendulum, 1.5)
    >>> pendulum.unwrapped.m
    1.5
"""

from __future__ import annotations

import contextlib
import difflib
import logging
import math
import re
from collections.abc import Callable, Iterator, Mapping
from typing import Any

import gymnasium as gym
import numpy as np

__all__ = [
    "AttributeApplier",
    "MujocoScaleApplier",
    "SetterApplier",
    "mujoco_model",
    "mujoco_warnings_caught",
    "mujoco_warnings_logged",
]

log = logging.getLogger(__name__)
_LOGGED: set[str] = set()

# model.<field>[<index>][<index>]...: a field of the MjModel (``opt.gravity`` too), then rows and columns.
_FIELD_PATH = re.compile(r"^model\.(?P<field>[A-Za-z_]\w*(?:\.[A-Za-z_]\w*)*)(?P<indices>(?:\[[^\[\]]+\])*)$")
_INDEX = re.compile(r"\[([^\[\]]+)\]")


def _numeric_attributes(env: gym.Env) -> list[str]:
    """The public scalar attributes of the unwrapped env, to suggest when an attribute name is wrong."""
    names = [k for k, v in vars(env.unwrapped).items() if not k.startswith("_") and _is_scalar(v)]
    return sorted(names)


def _is_scalar(value: Any) -> bool:
    return isinstance(value, int | float | np.integer | np.floating) and not isinstance(value, bool)


class AttributeApplier:
    """A parameter that is an attribute of the env: of ``env.unwrapped`` (Pendulum's ``m``) or of a wrapper.

    gymnasium's ``get_wrapper_attr``/``set_wrapper_attr`` find the outermost level that defines the attribute,
    so a task parameter held by the user's reward wrapper (a target velocity) works like a physical one.
    """

    def __init__(self, name: str, attribute: str) -> None:
        self.name = name
        self.attribute = attribute

    def bind(self, env: gym.Env, env_id: str) -> float:
        """Check that ``env`` has the attribute, a number; return its default value."""
        try:
            default = env.get_wrapper_attr(self.attribute)
        except AttributeError:
            known = ", ".join(_numeric_attributes(env)) or "none"
            raise ValueError(
                f"env.parameters.{self.name}: {env_id} has no attribute {self.attribute!r} (on env.unwrapped or a "
                f"wrapper); its numeric attributes: {known}"
            ) from None
        if not _is_scalar(default):
            raise ValueError(
                f"env.parameters.{self.name}: {env_id}'s {self.attribute} is {default!r}, not a number: "
                "give a setter for it"
            )
        return float(default)

    def apply(self, env: gym.Env, value: float) -> None:
        env.set_wrapper_attr(self.attribute, float(value))


def mujoco_model(env: gym.Env, where: str) -> Any:
    """``env.unwrapped.model``, the MuJoCo model of a gymnasium MuJoCo env, or a one-line ``ValueError``."""
    model = getattr(env.unwrapped, "model", None)
    if model is None or type(model).__name__ != "MjModel":
        raise ValueError(f"{where}: the env has no MuJoCo model (env.unwrapped.model) to scale a field of")
    return model


class MujocoScaleApplier:
    """A parameter that scales a MuJoCo model field: ``model.body_mass[torso]``, ``model.geom_friction[*][0]``.

    The field is an array of ``env.unwrapped.model`` (``opt.gravity`` too); the first index is a name of the
    object the field's prefix names (``body_``: a body, ``geom_``: a geom, ``jnt_``/``dof_``: a joint,
    ``actuator_``, ``site_``, ``tendon_``, ...), an integer, or ``*`` (every row); later indices are integers
    or ``*``. A value ``s`` sets the selected entries to ``s`` times their values in the unmodified model,
    so values never compound across episodes. After the fields of a row are set, ``mj_setConst`` recomputes
    the model's derived constants (subtree masses, the constraint solver's inverse weights).
    """

    # The object that names the rows of a field with this prefix (mujoco.mjtObj member names).
    _OBJECTS = {
        "body": "mjOBJ_BODY", "geom": "mjOBJ_GEOM", "jnt": "mjOBJ_JOINT", "dof": "mjOBJ_JOINT",
        "actuator": "mjOBJ_ACTUATOR", "site": "mjOBJ_SITE", "tendon": "mjOBJ_TENDON", "sensor": "mjOBJ_SENSOR",
        "cam": "mjOBJ_CAMERA", "light": "mjOBJ_LIGHT", "mat": "mjOBJ_MATERIAL", "eq": "mjOBJ_EQUALITY",
        "pair": "mjOBJ_PAIR", "mesh": "mjOBJ_MESH", "hfield": "mjOBJ_HFIELD", "tex": "mjOBJ_TEXTURE",
    }  # fmt: skip

    def __init__(self, name: str, path: str) -> None:
        self.name = name
        self.path = path
        self.where = f"env.parameters.{name}.scale={path}"
        match = _FIELD_PATH.match(path.replace(" ", ""))
        if match is None:
            raise ValueError(
                f"{self.where}: expected model.<field>[<name or index or *>]..., e.g. model.body_mass[torso]"
            )
        self.field = match["field"].split(".")
        self.indices = _INDEX.findall(match["indices"])
        self._default: np.ndarray | None = None
        self._index: tuple[Any, ...] = ()

    def _array(self, model: Any) -> np.ndarray:
        owner = model
        for i, part in enumerate(self.field):
            if not hasattr(owner, part):
                known = [k for k in dir(owner) if not k.startswith("_")]
                close = difflib.get_close_matches(part, known, n=3)
                hint = f"; did you mean {', '.join(close)}?" if close else ""
                raise ValueError(f"{self.where}: the MuJoCo model has no field {'.'.join(self.field[: i + 1])}{hint}")
            owner = getattr(owner, part)
        if not isinstance(owner, np.ndarray) or not np.issubdtype(owner.dtype, np.floating):
            raise ValueError(f"{self.where}: model.{'.'.join(self.field)} is not an array of numbers")
        return owner

    def _row(self, model: Any, token: str, rows: int) -> int | slice:
        import mujoco

        if token == "*":
            return slice(None)
        if re.fullmatch(r"-?\d+", token):
            if not -rows <= int(token) < rows:
                raise ValueError(f"{self.where}: index {token} is out of range for {rows} rows")
            return int(token)
        prefix = self.field[-1].split("_")[0] if len(self.field) == 1 else ""
        if prefix not in self._OBJECTS:
            raise ValueError(f"{self.where}: rows of model.{'.'.join(self.field)} have no names; give an index or *")
        kind = getattr(mujoco.mjtObj, self._OBJECTS[prefix])
        index = mujoco.mj_name2id(model, kind, token)
        if index < 0:
            count = {"mjOBJ_JOINT": model.njnt}.get(self._OBJECTS[prefix], rows)
            names = [mujoco.mj_id2name(model, kind, i) for i in range(count)]
            known = ", ".join(n for n in names if n) or "none"
            raise ValueError(f"{self.where}: the model has no {prefix} named {token!r}; its {prefix} names: {known}")
        if prefix == "dof":  # a joint's degrees of freedom: 1 for a hinge or slide, 3 for a ball, 6 for a free joint
            start = int(model.jnt_dofadr[index])
            count = {0: 6, 1: 3}.get(int(model.jnt_type[index]), 1)
            return slice(start, start + count)
        return index

    def bind(self, env: gym.Env, env_id: str) -> float:
        """Resolve the field and its entries on ``env``'s model and keep their unmodified values; the default is 1."""
        model = mujoco_model(env, self.where)
        array = self._array(model)
        if len(self.indices) > array.ndim:
            raise ValueError(f"{self.where}: model.{'.'.join(self.field)} has {array.ndim} dimensions")
        index: list[Any] = []
        for axis, token in enumerate(self.indices):
            if axis == 0:
                index.append(self._row(model, token, array.shape[0]))
            elif token == "*":
                index.append(slice(None))
            elif re.fullmatch(r"-?\d+", token) and -array.shape[axis] <= int(token) < array.shape[axis]:
                index.append(int(token))
            else:
                raise ValueError(f"{self.where}: [{token}] must be an index below {array.shape[axis]} or *")
        self._index = tuple(index)
        self._default = np.array(array[self._index], copy=True)
        return 1.0

    @property
    def selected(self) -> tuple[Any, ...]:
        """The numpy index of the entries it scales in the field (once bound)."""
        return self._index

    @property
    def defaults(self) -> np.ndarray:
        """The unmodified values of the entries it scales (once bound)."""
        if self._default is None:
            raise RuntimeError(f"{self.where}: bind the applier to an env first")
        return self._default

    def apply(self, env: gym.Env, value: float) -> None:
        # Each instance has its own model, built from the same files: the first one's values are every one's.
        self._array(env.unwrapped.model)[self._index] = self._default * float(value)


class SetterApplier:
    """The user's ``set_params(unwrapped_env, values)``, called with ``{name: value}`` of the parameters naming it."""

    def __init__(self, path: str, names: list[str], function: Callable[[gym.Env, dict[str, float]], Any]) -> None:
        self.path = path
        self.names = names
        self.function = function

    def apply(self, env: gym.Env, values: Mapping[str, float]) -> None:
        self.function(env.unwrapped, {name: float(values[name]) for name in self.names})


def finite(value: Any) -> bool:
    """Whether every entry of ``value`` (a number or an array) is finite."""
    array = np.asarray(value, dtype=np.float64)
    return bool(np.isfinite(array).all()) if array.size else True


def mujoco_warnings(env: gym.Env) -> list[str]:
    """The MuJoCo warnings raised on ``env``'s data since its last reset (an unstable simulation), by name."""
    data = getattr(env.unwrapped, "data", None)
    if data is None or not hasattr(data, "warning"):
        return []
    import mujoco

    names = [n for n in mujoco.mjtWarning.__members__ if n != "mjNWARNING"]
    return [n for n in names if data.warning[int(getattr(mujoco.mjtWarning, n))].number > 0]


def sign_change(default: float, low: float, high: float) -> tuple[str, float] | None:
    """The end of ``[low, high]`` that reaches 0 or the other side of it from ``default``, or ``None``.

    A default of 0 has no side to keep: any range passes.

    Example:
        >>> sign_change(1.0, 0.5, 2.0), sign_change(1.0, 0.0, 2.0), sign_change(-9.8, -12.0, 3.0)
        (None, ('low', 0.0), ('high', 3.0))
    """
    if math.isnan(default):
        return ("low", low)
    if default > 0 and low <= 0:
        return ("low", low)
    if default < 0 and high >= 0:
        return ("high", high)
    return None


def _log_once(message: str) -> None:
    if message not in _LOGGED:
        _LOGGED.add(message)
        log.info("MuJoCo: %s", message)


@contextlib.contextmanager
def _mujoco_warning_handler(handler: Callable[[str], Any]) -> Iterator[None]:
    """MuJoCo's warnings go to ``handler`` instead of its own, which prints and appends to ``MUJOCO_LOG.TXT``."""
    try:
        import mujoco
    except ImportError:  # not installed: gymnasium says so when it makes a MuJoCo env
        yield
        return
    previous = mujoco.get_mju_user_warning()
    mujoco.set_mju_user_warning(handler)
    try:
        yield
    finally:
        mujoco.set_mju_user_warning(previous)


@contextlib.contextmanager
def mujoco_warnings_caught() -> Iterator[list[str]]:
    """Collect MuJoCo's warnings into the list it yields: nothing printed, no ``MUJOCO_LOG.TXT`` written."""
    caught: list[str] = []
    with _mujoco_warning_handler(caught.append):
        yield caught


@contextlib.contextmanager
def mujoco_warnings_logged() -> Iterator[None]:
    """Route MuJoCo's warnings to ``logging``, each distinct one once, while building instances.

    MuJoCo's own handler prints every warning and appends it to ``MUJOCO_LOG.TXT`` in the working folder:
    a batch of a thousand HalfCheetah instances would print its compiler's deprecation notice a thousand times.
    """
    with _mujoco_warning_handler(_log_once):
        yield

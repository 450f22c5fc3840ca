"""Any gymnasium env whose physics has parameters, as a batched :class:`~hyperrl.envs.ParametricEnv` (``system: gym``).

An env yaml names the gymnasium id and, for each parameter, its training range and how a value reaches the
simulator; no code is needed for the common cases::

    name: pendulum_param
    system: gym
    env_id: Pendulum-v1
    parameters:
      m: {range: [0.5, 2.0], attribute: m}        # an attribute of env.unwrapped (or of a wrapper)
      l: {range: [0.5, 2.0], attribute: l}

``scale: model.body_mass[torso]`` scales a MuJoCo model field by the value (``model.geom_friction[*][0]``:
the sliding friction of every geom), ``setter: my_package.set_params`` names the user's own
``set_params(unwrapped_env, values: dict)``, and ``wrapper: my_package.TargetVelocity`` wraps every instance
(a reward that reads a task parameter such as a target velocity, given as ``attribute:`` with
``physical: false``).

How it runs: one gymnasium instance per row inside a :class:`gymnasium.vector.SyncVectorEnv` with autoreset
off (``AutoresetMode.DISABLED``); the rows the TorchRL side resets get their parameters applied, then a
``reset(seed=...)`` with a seed drawn from the env's own generator. That seed is the row's ``state``, in the
output of every reset and step: a gymnasium env has no settable state in general, but its reset is a function
of its seed, so ``reset(td)`` with a reset's output (its ``params`` and ``state``) replays that episode, and
:meth:`~hyperrl.envs.ParametricEnv.shared_starts` gives every cell of a generalization map the same starts
(common random numbers). Actions in ``[-1, 1]`` are scaled to
the env's ``Box``; observations are ``float32``; ``terminated`` and ``truncated`` are gymnasium's (plus
``max_steps``). The reward is the env's: ``action_cost`` is a MuJoCo env's control cost (``-info["reward_ctrl"]``),
0 elsewhere, and ``state_cost`` the rest.

Speed (frames/s of random-action rollouts through ``env.rollout``, ``n_envs=10``, one torch thread, measured
under a lock beside a long training study on the other core of a 2-core CPU; ``benchmarks/gym_backends.py``):

=========================================================  ===========  ==============
backend                                                    Pendulum-v1  HalfCheetah-v5
=========================================================  ===========  ==============
this env (gymnasium ``SyncVectorEnv``, autoreset off)      14,000       7,300
TorchRL ``SerialEnv`` of ``GymEnv``                        4,300        2,900
TorchRL ``ParallelEnv``, 2 workers of 5 ``GymEnv``         1,700        1,200
TorchRL ``GymEnv(num_envs=10)`` (``AsyncVectorEnv``)       1,600        1,500
=========================================================  ===========  ==============

TorchRL's per-env TensorDicts cost more than the physics of such small systems, and subprocess workers do
not pay on two shared cores.

Example:
    >>> from torchrl.envs.utils import check_env_specs
    >>> env = GymParamEnv(env_id="Pendulum-v1", parameters={"m": {"range": [0.5, 2.0], "attribute": "m"}},
    ...                   max_steps=20, batch_size=[4], seed=0)
    >>> env.param_names, env.m_range
    (('m',), (0.5, 2.0))
    >>> check_env_specs(env)
    >>> rollout = env.rollout(20)
    >>> rollout["next", "reward"].shape, rollout["next", "truncated"][:, -1].all().item()
    (torch.Size([4, 20, 1]), True)
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass, fields
from functools import partial
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from gymnasium.vector import AutoresetMode, SyncVectorEnv
from tensordict import TensorDictBase
from torchrl.data import Unbounded

from hyperrl.envs.base import ParametricEnv
from hyperrl.envs.gym_appliers import (
    AttributeApplier,
    MujocoScaleApplier,
    SetterApplier,
    mujoco_warnings_logged,
    sign_change,
)
from hyperrl.envs.gym_checks import RangeProbe, probe_actions

__all__ = ["GymParameter", "GymParamEnv", "SEED_LIMIT"]

log = logging.getLogger(__name__)

#: Reset seeds are drawn below this, ``2**24``, so that a float32 ``state`` holds them exactly.
SEED_LIMIT = 2**24


@dataclass
class GymParameter:
    """One parameter of mu: its training range and how its value reaches the simulator (exactly one of three).

    ``attribute``: the name of an attribute of the env (``env.unwrapped`` or a wrapper) set to the value;
    ``scale``: a MuJoCo model field (``model.body_mass[torso]``) set to the value times its default;
    ``setter``: the import path of ``set_params(unwrapped_env, values: dict)``, called with the values of
    the parameters that name it. ``physical``: a property of the plant (estimated when mu is unknown), as
    opposed to a task choice such as a target (``physical: false``).
    """

    range: list[float]
    attribute: str | None = None
    scale: str | None = None
    setter: str | None = None
    physical: bool = True

    @property
    def how(self) -> str:
        """``attribute``, ``scale`` or ``setter``: the key that says how the value is applied."""
        given = [f.name for f in fields(self) if f.name in ("attribute", "scale", "setter") and getattr(self, f.name)]
        if len(given) != 1:
            raise ValueError(f"give exactly one of attribute, scale or setter, got {', '.join(given) or 'none'}")
        return given[0]


def _parameter(name: str, spec: GymParameter | Mapping[str, Any]) -> GymParameter:
    if isinstance(spec, GymParameter):
        return spec
    if not isinstance(spec, Mapping):
        raise ValueError(f"env.parameters.{name}: expected a mapping (range, attribute | scale | setter), got {spec!r}")
    known = [f.name for f in fields(GymParameter)]
    unknown = [key for key in spec if key not in known]
    if unknown:
        raise ValueError(f"env.parameters.{name}.{unknown[0]}: unknown key; a parameter takes {', '.join(known)}")
    if "range" not in spec:
        raise ValueError(f"env.parameters.{name}: give its range, [low, high]")
    return GymParameter(**dict(spec))


def _import_callable(path: str, where: str, what: str = "") -> Callable[..., Any]:
    """The callable a dotted import path names, or one-line ``ValueError``s prefixed with the config key."""
    from hyperrl.envs.factory import import_object  # the factory imports the systems: import it late

    try:
        function = import_object(path)
    except ValueError as err:
        raise ValueError(f"{where}: {err}") from None
    if not callable(function):
        raise ValueError(f"{where}: {path!r} is not callable{what}")
    return function


class GymParamEnv(ParametricEnv):
    """A batch of gymnasium envs (``env_id``) whose parameters mu are drawn per episode: the module's doc says how.

    ``parameters``: ``{name: GymParameter or mapping}``, in the order of ``param_names``; ``env_kwargs``: keywords
    of ``gymnasium.make``; ``wrapper``: the import path of a callable ``env -> env`` (a ``gymnasium.Wrapper``)
    applied to every instance; ``max_steps``: the episode length (default: the id's ``max_episode_steps``).
    ``<name>_range`` keywords override a parameter's range (as for every system, e.g. the widened ranges of
    ``python -m hyperrl.estimation robustness``). Bad input (an unknown id, a missing attribute, body or field,
    an action space that is not a ``Box``, a physical range that reaches 0, a range end the simulator fails at,
    goes unstable at or ignores: :mod:`~hyperrl.envs.gym_checks`) is a one-line ``ValueError``.
    """

    system_name = "gym"
    state_dim = 1  # the seed of the episode's gymnasium reset

    def __init__(
        self,
        *,
        env_id: str,
        parameters: dict[str, GymParameter],
        env_kwargs: dict[str, Any] | None = None,
        wrapper: str | None = None,
        max_steps: int | None = None,
        batch_size: torch.Size | list[int] | int | None = None,
        device: torch.device | str | None = "cpu",
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
        **ranges: Sequence[float],
    ) -> None:
        self.env_id = str(env_id)
        self.env_kwargs = dict(env_kwargs or {})
        self.wrapper = wrapper
        self.parameter_specs = self._parameters(parameters, ranges)
        self.param_names = tuple(self.parameter_specs)
        self.params_dim = len(self.param_names)
        self.physical_params = tuple(n for n, p in self.parameter_specs.items() if p.physical)
        if max_steps is not None and not (isinstance(max_steps, int) and max_steps >= 1):
            raise ValueError(f"env.max_steps must be an integer >= 1, got {max_steps!r}")
        self._wrap = self._import_wrapper(wrapper)
        first = self._make_instance(max_steps)
        self.max_steps = int(max_steps if max_steps is not None else first.spec.max_episode_steps)
        self._check_spaces(first)
        self._bind_appliers(first)
        self._probe()
        super().__init__(batch_size=batch_size, device=device, seed=seed, dtype=dtype)
        instances = [first] + [self._make_instance(self.max_steps) for _ in range(self.n_envs - 1)]
        self._vector = SyncVectorEnv(
            [lambda env=env: env for env in instances], copy=False, autoreset_mode=AutoresetMode.DISABLED
        )
        self._obs = torch.zeros(self.n_envs, self.obs_dim, dtype=dtype, device=self.device)
        self._ended = np.zeros(self.n_envs, dtype=bool)
        self._seeds = torch.zeros(self.n_envs, 1, dtype=dtype, device=self.device)  # each row's episode: its state

    # ------------------------------------------------------------------ configuration
    def _parameters(
        self, parameters: Mapping[str, GymParameter | Mapping[str, Any]], ranges: Mapping[str, Sequence[float]]
    ) -> dict[str, GymParameter]:
        if not isinstance(parameters, Mapping) or not parameters:
            raise ValueError(
                "env.parameters: give at least one parameter, {name: {range: [low, high], attribute: ...}}"
            )
        specs = {str(name): _parameter(str(name), spec) for name, spec in parameters.items()}
        for key in ranges:
            if not (key.endswith("_range") and key.removesuffix("_range") in specs):
                takes = ", ".join(["env_id", "parameters", "env_kwargs", "wrapper", "max_steps"])
                raise ValueError(f"env.{key}: unknown key; GymParamEnv takes {takes} and <parameter>_range")
        for name, spec in specs.items():
            if not name.isidentifier():
                raise ValueError(
                    f"env.parameters.{name}: a parameter's name must be an identifier (letters, digits, _)"
                )
            try:
                spec.how  # noqa: B018 (checks that exactly one applier is given)
            except ValueError as err:
                raise ValueError(f"env.parameters.{name}: {err}") from None
            given = ranges.get(f"{name}_range", spec.range)
            checked = self._range(f"parameters.{name}.range", given, "env")
            specs[name] = GymParameter(**{**asdict(spec), "range": list(checked)})
            setattr(self, f"{name}_range", checked)  # where the library reads a parameter's range
        return specs

    @staticmethod
    def _import_wrapper(wrapper: str | None) -> Callable[[gym.Env], gym.Env] | None:
        if wrapper is None:
            return None
        return _import_callable(wrapper, "env.wrapper", " (a gymnasium.Wrapper class)")

    def _make_instance(self, max_steps: int | None) -> gym.Env:
        limit = {} if max_steps is None else {"max_episode_steps": max_steps}
        try:
            with mujoco_warnings_logged():
                env = gym.make(self.env_id, **self.env_kwargs, **limit)
        except gym.error.DependencyNotInstalled as err:
            raise ValueError(f"env.env_id={self.env_id}: {err} (or pip install -e '.[mujoco]')") from None
        except (gym.error.Error, ImportError, TypeError, ValueError) as err:
            raise ValueError(f"env.env_id={self.env_id}: cannot make it: {' '.join(str(err).split())}") from None
        if max_steps is None and (env.spec is None or env.spec.max_episode_steps is None):
            env.close()
            raise ValueError(f"env.max_steps: {self.env_id} has no max_episode_steps; give max_steps")
        return self._wrap(env) if self._wrap is not None else env

    def _check_spaces(self, env: gym.Env) -> None:
        action_space, observation_space = env.action_space, env.observation_space
        if not isinstance(action_space, gym.spaces.Box):
            raise ValueError(
                f"env.env_id={self.env_id}: its action space is {action_space}, not a Box: the agents act in a "
                "continuous box"
            )
        if not (np.isfinite(action_space.low).all() and np.isfinite(action_space.high).all()):
            raise ValueError(
                f"env.env_id={self.env_id}: its action Box {action_space} is unbounded: [-1, 1] has no image"
            )
        if not isinstance(observation_space, gym.spaces.Box):
            raise ValueError(f"env.env_id={self.env_id}: its observation space is {observation_space}, not a Box")
        self.obs_dim = int(np.prod(observation_space.shape))
        self.action_dim = int(np.prod(action_space.shape))
        self._action_shape = action_space.shape
        self._action_dtype = action_space.dtype
        self._action_low = action_space.low.astype(np.float64).reshape(-1)
        self._action_half_width = (action_space.high.astype(np.float64).reshape(-1) - self._action_low) / 2

    def _bind_appliers(self, env: gym.Env) -> None:
        """Build each parameter's applier, check it against ``env``, and check its range against its default."""
        self._attributes: list[tuple[int, AttributeApplier]] = []
        self._scales: list[tuple[int, MujocoScaleApplier]] = []
        setters: dict[str, list[str]] = {}
        for i, (name, spec) in enumerate(self.parameter_specs.items()):
            how = spec.how
            if how == "setter":
                setters.setdefault(str(spec.setter), []).append(name)
                continue
            if how == "attribute":
                applier: AttributeApplier | MujocoScaleApplier = AttributeApplier(name, str(spec.attribute))
                self._attributes.append((i, applier))
            else:
                applier = MujocoScaleApplier(name, str(spec.scale))
                self._scales.append((i, applier))
            default = applier.bind(env, self.env_id)
            low, high = spec.range
            changed = sign_change(default, low, high) if spec.physical else None
            if changed is not None:
                # A mass, length or friction (or the scale of one) neither vanishes nor changes sign: the
                # simulator may run (a massless body), but not a physical system.
                end, value = changed
                what, target = ("its", spec.attribute) if how == "attribute" else ("a scale's", spec.scale)
                does = f"makes {target} 0" if value == 0 else f"flips the sign of {target}"
                raise ValueError(
                    f"env.parameters.{name}.range=[{low:g}, {high:g}]: a physical parameter keeps the sign of "
                    f"{what} default, {default:g}, strictly: its {end} end, {value:g}, {does} (physical: false for a "
                    "task parameter that may reach or cross 0)"
                )
        self._setters = []
        for path, names in setters.items():
            function = _import_callable(path, f"env.parameters.{names[0]}.setter")
            self._setters.append(SetterApplier(path, names, function))
        self._index = {name: i for i, name in enumerate(self.param_names)}

    def _probe(self) -> None:
        """Refuse ends of the ranges the simulator fails at, goes unstable at, or ignores (on instances of its own)."""
        ranges = {name: tuple(spec.range) for name, spec in self.parameter_specs.items()}
        make, actions = partial(self._make_instance, self.max_steps), probe_actions(self.action_dim)
        RangeProbe(self.env_id, ranges, make, self._apply, self._scaled_action(actions), self._scales).check()

    # ------------------------------------------------------------------ applying mu
    def _apply(self, env: gym.Env, values: np.ndarray) -> None:
        """Write one row's parameter values ``values`` ``(params_dim,)`` into its instance, before its reset."""
        for i, applier in self._attributes:
            applier.apply(env, values[i])
        for i, applier in self._scales:
            applier.apply(env, values[i])
        if self._scales:
            import mujoco

            # Derived constants (subtree masses, the constraint solver's inverse weights) follow the new fields.
            mujoco.mj_setConst(env.unwrapped.model, env.unwrapped.data)
        for setter in self._setters:
            setter.apply(env, {name: values[self._index[name]] for name in setter.names})

    def _scaled_action(self, action: np.ndarray) -> np.ndarray:
        """``[-1, 1]`` actions ``(n, action_dim)`` to the env's Box, in its shape and dtype."""
        scaled = self._action_low + (action + 1.0) * self._action_half_width
        return scaled.astype(self._action_dtype).reshape(len(action), *self._action_shape)

    @property
    def instances(self) -> list[gym.Env]:
        """The gymnasium env of each row (flat order)."""
        return list(self._vector.envs)

    # ------------------------------------------------------------------ the ParametricEnv contract
    def _draw_seeds(self, n: int) -> torch.Tensor:
        return torch.randint(0, SEED_LIMIT, (n,), generator=self._rng, device=self.device)

    def _sample_params(self, n: int) -> torch.Tensor:
        return torch.stack([self._uniform(n, tuple(p.range)) for p in self.parameter_specs.values()], dim=-1)

    def _shared_states(self, params: torch.Tensor, cells: int, episodes: int) -> torch.Tensor:
        seeds = self._draw_seeds(episodes).to(self.dtype)
        return seeds[None, :, None].expand(cells, episodes, 1).reshape(cells * episodes, 1)

    def _reset_rows(self, rows: torch.Tensor, state: torch.Tensor | None) -> None:
        seeds = self._draw_seeds(rows.numel()) if state is None else state[:, 0]
        if state is not None and not ((seeds >= 0) & (seeds < SEED_LIMIT) & (seeds == seeds.round())).all():
            raise ValueError(f"GymParamEnv.reset: 'state' holds reset seeds, integers in [0, {SEED_LIMIT})")
        flat_rows = rows.cpu().numpy()
        values = self._params[rows].double().cpu().numpy()
        envs = self._vector.envs
        for row, row_values in zip(flat_rows, values, strict=True):
            self._apply(envs[row], row_values)
        mask = np.zeros(self.n_envs, dtype=bool)
        mask[flat_rows] = True
        seed_list: list[int | None] = [None] * self.n_envs
        for row, row_seed in zip(flat_rows, seeds.long().cpu().tolist(), strict=True):
            seed_list[row] = int(row_seed)
        obs, _ = self._vector.reset(seed=seed_list, options={"reset_mask": mask})
        self._obs[rows] = torch.as_tensor(obs.reshape(self.n_envs, -1)[flat_rows], device=self.device).to(self.dtype)
        self._ended[flat_rows] = False
        self._seeds[rows, 0] = seeds.to(self._seeds)

    def _observe(self) -> torch.Tensor:
        return self._obs.reshape(*self.batch_size, self.obs_dim).clone()

    def _make_specs(self) -> None:
        super()._make_specs()
        # The episode's reset seed rides along, so that reset(td) with a reset's or a step's output replays it.
        self.observation_spec["state"] = Unbounded(shape=(*self.batch_size, 1), dtype=self.dtype, device=self.device)

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs: Any) -> TensorDictBase:
        return super()._reset(tensordict, **kwargs).set("state", self._seeds.reshape(*self.batch_size, 1).clone())

    def _step(self, tensordict: TensorDictBase) -> TensorDictBase:
        if self._ended.any():
            rows = np.flatnonzero(self._ended).tolist()
            raise RuntimeError(f"GymParamEnv.step: rows {rows} ended their episode; reset them (td['_reset']) first")
        action = self._action(tensordict).detach().double().cpu().numpy()  # a policy's output may carry its graph
        obs, reward, terminated, truncated, infos = self._vector.step(self._scaled_action(action))
        self._step_count += 1
        truncated = truncated | (self._step_count >= self.max_steps).cpu().numpy()
        self._ended = terminated | truncated
        self._obs = torch.as_tensor(obs.reshape(self.n_envs, -1), device=self.device).to(self.dtype)
        reward = torch.as_tensor(reward, device=self.device).to(self.dtype)
        control = infos.get("reward_ctrl")  # a MuJoCo env's (negative) control cost
        action_cost = torch.zeros_like(reward) if control is None else -torch.as_tensor(control).to(reward)
        out = self._pack_step(
            -reward - action_cost,
            action_cost,
            torch.as_tensor(terminated, device=self.device),
            torch.as_tensor(truncated, device=self.device),
        )
        return out.set("state", self._seeds.reshape(*self.batch_size, 1).clone())

    def close(self, *, raise_if_closed: bool = True) -> None:
        if getattr(self, "_vector", None) is not None:
            self._vector.close()
        super().close(raise_if_closed=raise_if_closed)

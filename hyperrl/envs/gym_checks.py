"""Refuse, before any training, the parameter ranges of a ``system: gym`` env that its simulator cannot run or ignores.

:class:`RangeProbe` runs :data:`PROBE_STEPS` seeded random actions (uniform in ``[-1, 1]``, from
``numpy.random.default_rng(PROBE_SEED)``), episode after episode from the reset seeds ``PROBE_SEED``,
``PROBE_SEED + 1``, ..., on two gymnasium instances of its own, with Python's, NumPy's and torch's global
generators restored afterwards: the env's instances and generators never see it. It refuses

* a corner of the parameter box (all parameters at their low ends, then all at their high ends) where the
  simulator raises, warns (any MuJoCo warning counter of ``data.warning``: an unstable simulation; MuJoCo's
  own printing and its ``MUJOCO_LOG.TXT`` are kept silent), or returns an observation or reward that is not
  finite or beyond :data:`VALUE_BOUND`, or where a moving MuJoCo body has no mass (the model MuJoCo's compiler
  refuses, which its simulator runs quietly); where several parameters exist, the one whose end fails alone
  (the others at mid-range) is named;
* a parameter that changes nothing: its low and high ends (the others at mid-range) give the same
  observations and rewards (within :data:`EFFECT_TOLERANCE`) under the same actions and reset seeds, as
  the floor's friction of Hopper, whose foot's larger friction MuJoCo takes in every contact.

Each refusal is a one-line ``ValueError`` naming the parameter, the end and the reason.

Example:
    >>> from hyperrl.envs.gym_param import GymParamEnv
    >>> GymParamEnv(env_id="Pendulum-v1", parameters={"s": {"range": [50, 100], "attribute": "max_speed"}})
    Traceback (most recent call last):
    ValueError: env.parameters.s.range=[50, 100]: the parameter changes nothing: Pendulum-v1 ...
"""

from __future__ import annotations

import contextlib
import logging
import random
from collections.abc import Callable, Iterator, Mapping, Sequence

import gymnasium as gym
import numpy as np
import torch

from hyperrl.envs.gym_appliers import MujocoScaleApplier, mujoco_warnings, mujoco_warnings_caught

__all__ = ["EFFECT_TOLERANCE", "PROBE_SEED", "PROBE_STEPS", "VALUE_BOUND", "RangeProbe", "probe_actions"]

log = logging.getLogger(__name__)

#: Steps of each probe run: enough for a diverging simulation or an unused parameter to show, ~0.1 s of a
#: MuJoCo locomotion env on one core.
PROBE_STEPS = 250
#: The seed of the probe's actions and of its first reset: the check is the same at every construction.
PROBE_SEED = 0
#: The largest absolute observation or reward a probe run may reach: far beyond the units of the systems one trains
#: on (a HalfCheetah velocity is ~10), and reached at once by a diverging MuJoCo simulation.
VALUE_BOUND = 1e6
#: The relative (and absolute) difference below which the trajectories at a parameter's two ends are the same.
EFFECT_TOLERANCE = 1e-12

Apply = Callable[[gym.Env, np.ndarray], None]


class _Refused(Exception):
    """Why a probe run is refused: ``verb`` ("fails", "is unstable"), a one-line ``why``, and whether it ``stepped``."""

    def __init__(self, verb: str, why: str, stepped: bool = True) -> None:
        super().__init__(why)
        self.verb, self.why, self.stepped = verb, why, stepped

    def during(self, steps: int) -> str:
        return f", under {steps} seeded random actions" if self.stepped else ""


def probe_actions(action_dim: int, steps: int = PROBE_STEPS) -> np.ndarray:
    """The probe's ``(steps, action_dim)`` actions in ``[-1, 1]``: the same at every call.

    Example:
        >>> a = probe_actions(2)
        >>> a.shape, bool((abs(a) <= 1).all()), bool((a == probe_actions(2)).all())
        ((250, 2), True, True)
    """
    return np.random.default_rng(PROBE_SEED).uniform(-1.0, 1.0, (steps, action_dim))


@contextlib.contextmanager
def global_rngs_kept() -> Iterator[None]:
    """Restore Python's, NumPy's and torch's global generators: a user's env drawing from them never sees the probe."""
    states = random.getstate(), np.random.get_state(), torch.get_rng_state()
    try:
        yield
    finally:
        random.setstate(states[0])
        np.random.set_state(states[1])
        torch.set_rng_state(states[2])


def _check_row(row: np.ndarray) -> None:
    """Refuse a step's ``[*observation, reward]`` that is not finite or beyond :data:`VALUE_BOUND`."""
    if np.abs(row).max() <= VALUE_BOUND:  # the common case in one reduction (False for a NaN)
        return
    for what, values in (("observation", row[:-1]), ("reward", row[-1:])):
        if not np.isfinite(values).all():
            raise _Refused("is unstable", f"its {what} is not finite")
        peak = float(np.abs(values).max(initial=0.0))
        if peak > VALUE_BOUND:
            raise _Refused("is unstable", f"|{what}| reaches {peak:.3g}, beyond the probe's bound {VALUE_BOUND:g}")


def _check_moving_masses(env: gym.Env) -> None:
    """Refuse what MuJoCo's compiler refuses: a moving body whose welded group has no mass or no inertia.

    The simulator itself runs such a body (a joint's armature keeps the mass matrix invertible), so no step
    would show it.
    """
    model = getattr(env.unwrapped, "model", None)
    if model is None or type(model).__name__ != "MjModel":
        return
    import mujoco

    groups = model.body_weldid
    mass = np.bincount(groups, weights=model.body_mass, minlength=model.nbody)
    inertia = np.stack([np.bincount(groups, model.body_inertia[:, k], model.nbody) for k in range(3)], axis=-1)
    moving = np.flatnonzero(model.body_jntnum > 0)
    bad = moving[(mass[moving] < mujoco.mjMINVAL) | (inertia[moving] < mujoco.mjMINVAL).any(axis=-1)]
    if bad.size:
        names = ", ".join(mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, int(b)) or f"body {b}" for b in bad)
        raise _Refused(
            "fails",
            f"MuJoCo's compiler refuses such a model: mass and inertia of moving bodies must be larger than "
            f"mjMINVAL ({names})",
            stepped=False,
        )


def _warned(env: gym.Env) -> list[str]:
    """:func:`mujoco_warnings`, after a cheap look at the counters (called at every step of the probe)."""
    numbers = getattr(getattr(getattr(env.unwrapped, "data", None), "warning", None), "number", None)
    if numbers is not None and not np.any(numbers):
        return []
    return mujoco_warnings(env)


def _close(a: np.ndarray, b: np.ndarray) -> bool:
    return a.shape == b.shape and bool(np.allclose(a, b, rtol=EFFECT_TOLERANCE, atol=EFFECT_TOLERANCE))


class RangeProbe:
    """The checks of the module's doc on the ranges ``{name: (low, high)}`` of env ``env_id``.

    ``make`` builds a fresh instance of the env, ``apply(instance, values)`` writes parameter values (in the
    order of ``ranges``) into one, ``actions`` are the probe's actions in the env's ``Box``, and ``scales``
    the MuJoCo appliers by parameter index (to say why a friction changes nothing).
    """

    def __init__(
        self,
        env_id: str,
        ranges: Mapping[str, tuple[float, float]],
        make: Callable[[], gym.Env],
        apply: Apply,
        actions: np.ndarray,
        scales: Sequence[tuple[int, MujocoScaleApplier]] = (),
    ) -> None:
        self.env_id = env_id
        self.names = tuple(ranges)
        self.lows = np.array([float(r[0]) for r in ranges.values()])
        self.highs = np.array([float(r[1]) for r in ranges.values()])
        self.make, self.apply, self.actions = make, apply, actions
        self.scales = dict(scales)
        self._caught: list[str] = []

    def check(self) -> None:
        """Raise the first refusal as a one-line ``ValueError``; return quietly when the ranges pass."""
        envs: list[gym.Env] = []
        # The instances are made with MuJoCo's compiler notices logged; what the runs raise is caught.
        with global_rngs_kept(), mujoco_warnings_caught() as self._caught:
            try:
                envs += [self.make(), self.make()]
                ends = self._check_corners(envs[0])
                for i in range(len(self.names)):
                    self._check_effect((envs[0], envs[1]), i, ends)
            finally:
                for env in envs:
                    env.close()
        log.debug("%s: the ranges of %s pass the probe", self.env_id, ", ".join(self.names))

    # ------------------------------------------------------------------ runs
    def _trajectory(
        self, env: gym.Env, values: np.ndarray, on_step: Callable[[gym.Env], None] | None = None
    ) -> Iterator[np.ndarray]:
        """``[*observation, reward]`` of each reset and step at parameter ``values``; raises ``_Refused``."""
        try:
            self.apply(env, values)
            _check_moving_masses(env)
            obs, _ = env.reset(seed=PROBE_SEED)
            episodes = 0
            yield self._row(env, obs, 0.0)
            for action in self.actions:
                obs, reward, terminated, truncated, _ = env.step(action)
                if on_step is not None:
                    on_step(env)
                yield self._row(env, obs, reward)
                if terminated or truncated:
                    episodes += 1
                    obs, _ = env.reset(seed=PROBE_SEED + episodes)
                    yield self._row(env, obs, 0.0)
        except _Refused:
            raise
        except Exception as err:  # the user's simulator, setter or wrapper: any error is a refusal
            raise _Refused("fails", f"{type(err).__name__}: {' '.join(str(err).split())}") from None

    def _row(self, env: gym.Env, obs: object, reward: object) -> np.ndarray:
        warned = _warned(env)  # before the values: MuJoCo resets a diverging state to a finite one
        if warned:  # the runs stop at their first warning: the first message caught is this one
            text = f" ({' '.join(self._caught[0].split())})" if self._caught else ""
            raise _Refused("is unstable", f"MuJoCo warns {', '.join(warned)}{text}")
        row = np.append(np.asarray(obs, dtype=np.float64).reshape(-1), float(reward))  # type: ignore[arg-type]
        _check_row(row)
        return row

    def _run(self, env: gym.Env, values: np.ndarray) -> list[np.ndarray]:
        return list(self._trajectory(env, values))

    def _mid(self, i: int, value: float) -> np.ndarray:
        values = (self.lows + self.highs) / 2
        values[i] = value
        return values

    # ------------------------------------------------------------------ the corners
    def _check_corners(self, env: gym.Env) -> dict[str, list[np.ndarray]]:
        """Run both corners in full; return their trajectories by end."""
        ends = {}
        for end, values in (("low", self.lows), ("high", self.highs)):
            try:
                ends[end] = self._run(env, values)
            except _Refused as err:
                raise self._blame(env, end, err) from None
        return ends

    def _blame(self, env: gym.Env, end: str, err: _Refused) -> ValueError:
        """The refusal of the first parameter whose ``end`` fails alone, else of the corner as a whole."""
        if len(self.names) == 1:
            return self._refusal(0, end, err)
        for i in range(len(self.names)):
            try:
                self._run(env, self._mid(i, (self.lows if end == "low" else self.highs)[i]))
            except _Refused as alone:
                return self._refusal(i, end, alone)
        corner = self.lows if end == "low" else self.highs
        shown = ", ".join(f"{n}={v:g}" for n, v in zip(self.names, corner, strict=True))
        return ValueError(
            f"env.parameters: {self.env_id} {err.verb} at the {end} ends of the ranges ({shown})"
            f"{err.during(len(self.actions))}: {err.why}"
        )

    def _refusal(self, i: int, end: str, err: _Refused) -> ValueError:
        value = (self.lows if end == "low" else self.highs)[i]
        others = " (the others at mid-range)" if len(self.names) > 1 else ""
        return ValueError(
            f"{self._where(i)}: {self.env_id} {err.verb} at its {end} end, {value:g}{others}"
            f"{err.during(len(self.actions))}: {err.why}"
        )

    def _where(self, i: int) -> str:
        return f"env.parameters.{self.names[i]}.range=[{self.lows[i]:g}, {self.highs[i]:g}]"

    # ------------------------------------------------------------------ does each parameter act?
    def _check_effect(self, envs: tuple[gym.Env, gym.Env], i: int, ends: Mapping[str, list[np.ndarray]]) -> None:
        if self.lows[i] == self.highs[i]:  # a fixed value: nothing to vary
            return
        if len(self.names) == 1:  # the corners are the parameter's ends
            low, high = ends["low"], ends["high"]
            same = len(low) == len(high) and all(_close(a, b) for a, b in zip(low, high, strict=True))
        else:
            same = self._same(envs, self._mid(i, self.lows[i]), self._mid(i, self.highs[i]), i)
        if same:
            raise ValueError(
                f"{self._where(i)}: the parameter changes nothing: {self.env_id} gives the same observations and "
                f"rewards at its low and high ends under the same {len(self.actions)} seeded random actions and "
                f"reset seeds{self._why_same(envs[0], i)}"
            )

    def _same(self, envs: tuple[gym.Env, gym.Env], low: np.ndarray, high: np.ndarray, i: int) -> bool:
        """Whether the two trajectories agree, stepped side by side up to their first difference."""
        runs = [self._trajectory(env, values) for env, values in zip(envs, (low, high), strict=True)]
        while True:
            rows = []
            for end, run in zip(("low", "high"), runs, strict=True):
                try:
                    rows.append(next(run, None))
                except _Refused as err:  # inside the box, away from the corners: still a refusal
                    raise self._refusal(i, end, err) from None
            if rows[0] is None or rows[1] is None:
                return rows[0] is None and rows[1] is None
            if not _close(rows[0], rows[1]):
                return False

    def _why_same(self, env: gym.Env, i: int) -> str:
        applier = self.scales.get(i)
        if applier is None:
            return ": nothing the env returns reads it in these steps"
        if not np.any(applier.defaults):
            return f": the entries of {applier.path} are 0 in the model, and a scale leaves 0 at 0"
        if applier.field == ["geom_friction"]:
            return self._friction_contacts(env, i, applier)
        return f": nothing the env returns reads {applier.path} in these steps"

    def _friction_contacts(self, env: gym.Env, i: int, applier: MujocoScaleApplier) -> str:
        """Say which geoms the scaled ones touch in the probe, and with what friction."""
        import mujoco

        model = env.unwrapped.model
        scaled = set(np.arange(model.ngeom)[applier.selected[0]].reshape(-1).tolist())
        touched: set[tuple[int, int]] = set()

        def record(instance: gym.Env) -> None:
            data = instance.unwrapped.data
            for pair in data.contact[: data.ncon].geom.tolist():
                touched.update((g, h) for g, h in (pair, pair[::-1]) if g in scaled)

        for _ in self._trajectory(env, self._mid(i, self.lows[i]), on_step=record):
            pass

        def name(g: int) -> str:
            return mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_GEOM, g) or f"geom {g}"

        if not touched:
            return f"; the geoms it scales ({', '.join(sorted(name(g) for g in scaled))}) touch nothing in these steps"
        column = applier.selected[1] if len(applier.selected) > 1 else slice(None)
        frictions = []
        for value in (self.lows[i], self.highs[i]):
            self.apply(env, self._mid(i, value))  # the fields only: nothing steps
            frictions.append(np.array(model.geom_friction[:, column], copy=True))

        def friction(g: int) -> str:
            low, high = (" ".join(f"{v:g}" for v in np.atleast_1d(f[g])) for f in frictions)
            return f"{name(g)} (friction {low})" if low == high else f"{name(g)} (friction {low} to {high})"

        pairs = "; ".join(f"{friction(g)} touches {friction(h)}" for g, h in sorted(touched))
        return f"; MuJoCo takes the larger friction of the two geoms in contact, and in these steps only {pairs}"

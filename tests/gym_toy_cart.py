"""A user's own gymnasium env, as a user would write it: a cart pushed along a line toward a target.

Nothing here knows HypeRL. ``GymParamEnv`` reaches its three parameters three ways: ``mass`` is an attribute of
the env, ``drag`` goes through the user's :func:`set_drag`, and ``target`` is an attribute of the reward wrapper
:class:`TargetReward` (a task parameter). Importing the module registers ``ToyCart-v0``, so an env yaml names it
``env_id: gym_toy_cart:ToyCart-v0``.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

WALL = 2.0  # the episode terminates when the cart hits a wall at |x| = WALL


class ToyCart(gym.Env):
    """x'' = (force - drag x') / mass, Euler steps of 0.1; reward -x^2; force in [-3, 3]."""

    def __init__(self) -> None:
        self.mass = 1.0
        self.drag = 0.1
        self.dt = 0.1
        self.action_space = gym.spaces.Box(-3.0, 3.0, shape=(1,), dtype=np.float32)
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(2,), dtype=np.float64)
        self.x = self.v = self.last_force = 0.0

    def _obs(self) -> np.ndarray:
        return np.array([self.x, self.v])

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.x, self.v = float(self.np_random.uniform(-1.0, 1.0)), 0.0
        return self._obs(), {}

    def step(self, action):
        self.last_force = float(np.asarray(action).reshape(-1)[0])
        self.v += (self.last_force - self.drag * self.v) / self.mass * self.dt
        self.x += self.v * self.dt
        return self._obs(), -(self.x**2), abs(self.x) >= WALL, False, {}


class TargetReward(gym.Wrapper):
    """The reward of reaching ``target`` instead of 0: a task parameter the reward reads."""

    def __init__(self, env: gym.Env) -> None:
        super().__init__(env)
        self.target = 0.0

    def step(self, action):
        obs, _, terminated, truncated, info = self.env.step(action)
        return obs, -((self.env.unwrapped.x - self.target) ** 2), terminated, truncated, info


def set_drag(env: ToyCart, values: dict[str, float]) -> None:
    """The user's own setter: checks its value as the simulator would."""
    if values["drag"] < 0:
        raise ValueError(f"drag must be >= 0, got {values['drag']}")
    env.drag = values["drag"]


if "ToyCart-v0" not in gym.registry:
    gym.register("ToyCart-v0", entry_point=ToyCart, max_episode_steps=50)

"""Gymnasium adapters, so that Stable-Baselines3 or CleanRL users can train on the same systems.

The flat ``Box`` observation is the paper's ``z = concat(observation, params)``.
"""

from __future__ import annotations

import math
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from tensordict import TensorDict

from hyperrl.envs.factory import resolve_system

__all__ = ["HypeRLGymEnv", "register_gymnasium_envs", "GYM_IDS"]

GYM_IDS: dict[str, tuple[str, dict[str, Any]]] = {
    "hyperrl/KuramotoSivashinsky-v0": ("ks", {"nu_range": (0.0, 0.0)}),
    "hyperrl/KuramotoSivashinskyParam-v0": ("ks", {"nu_range": (-0.25, 0.25)}),
    "hyperrl/DoubleGyre-v0": ("gyre", {}),
    "hyperrl/DoubleGyreParam-v0": (
        "gyre",
        {"A_range": (0.1, 0.4), "omega_range": (2 * math.pi / 10, math.pi)},
    ),
}


class HypeRLGymEnv(gym.Env):
    """A single (unbatched) HypeRL system behind the gymnasium API.

    ``system`` is what a config's ``system`` key takes (``"gyre"``, ``"ks"``, ``"gym"``, a plug-in's import
    path), ``env_kwargs`` the config's other keys: a ``system: gym`` config (``conf/env/cheetah_param.yaml``)
    gives its gymnasium env with mu drawn per episode and ``z`` as the observation.

    Example:
        >>> import gymnasium as gym
        >>> import hyperrl  # registers the ids
        >>> env = gym.make("hyperrl/DoubleGyreParam-v0")
        >>> obs, info = env.reset(seed=0)
        >>> obs.shape  # [x, y, k/K, x_target, y_target, A, omega]
        (7,)
    """

    metadata = {"render_modes": []}

    def __init__(self, system: str = "gyre", **env_kwargs: Any) -> None:
        env_kwargs.setdefault("device", "cpu")
        self.env = resolve_system(system)(batch_size=[], **env_kwargs)
        dim = self.env.obs_dim + self.env.params_dim
        self.observation_space = gym.spaces.Box(-np.inf, np.inf, shape=(dim,), dtype=np.float32)
        self.action_space = gym.spaces.Box(-1.0, 1.0, shape=(self.env.action_dim,), dtype=np.float32)
        self._td: TensorDict | None = None

    def _obs(self, td: TensorDict) -> np.ndarray:
        z = torch.cat((td["observation"], td["params"]), dim=-1)
        return z.detach().cpu().numpy().astype(np.float32)

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        if seed is not None:
            self.env.set_seed(seed)
        elif self._td is None:
            self.env.set_seed(int(self.np_random.integers(2**62)))
        given = TensorDict({}, batch_size=[])
        for key in ("params", "state"):
            if options and key in options:
                given[key] = torch.as_tensor(np.asarray(options[key]), dtype=self.env.dtype)
        self._td = self.env.reset(given)
        return self._obs(self._td), {}

    def step(self, action: np.ndarray):
        if self._td is None:
            raise RuntimeError("HypeRLGymEnv: call reset() before step()")
        action = torch.as_tensor(np.asarray(action, dtype=np.float32), dtype=self.env.dtype)
        self._td["action"] = action.reshape(self.env.action_dim)
        out = self.env.step(self._td)["next"]
        self._td = out.exclude("reward", "done", "terminated", "truncated", "state_cost", "action_cost")
        info = {"state_cost": float(out["state_cost"]), "action_cost": float(out["action_cost"])}
        return self._obs(out), float(out["reward"]), bool(out["terminated"]), bool(out["truncated"]), info


def register_gymnasium_envs() -> None:
    for env_id, (system, kwargs) in GYM_IDS.items():
        if env_id not in gym.registry:
            gym.register(id=env_id, entry_point=HypeRLGymEnv, kwargs={"system": system, **kwargs})

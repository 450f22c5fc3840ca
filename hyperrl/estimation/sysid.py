"""System identification by gradient through the pure transition of the system (``ParametricEnv.transition``).

The physical parameters of each window are fitted, batched over windows and over several starts (the loss
has local minima: the gyre's ``omega`` enters through ``sin(omega t)``), by Adam on unbounded variables that
a sigmoid maps to the training range widened by ``margin`` of its width on each side. The start with the
lowest loss wins. The fit runs in float64, through the transition of a float64 env of the window's
configuration: the same physics as the env's own step, without its float32 round-off.

- Gyre: the observation is the particle's position and the step index, so each transition of the window is
  a one-step prediction through the gyre's transition (the env's control velocity and clamping to the
  domain; the actions clipped as the env clips them); the loss is the mean squared prediction error.
- KS: the 8 sensors do not determine the state, so the unobserved state at the window's start is fitted
  jointly with ``nu`` (a 4D-Var problem through the KS transition, :meth:`~hyperrl.dynamics.KSSolver.advance`):
  the loss is the mean squared misfit of the sensor readings over the window. It starts from the periodic
  linear interpolation of the first readings.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import torch
from tensordict import TensorDictBase

from hyperrl.envs import GyreEnv, KSEnv, ParametricEnv, make_env
from hyperrl.envs.factory import import_object, system_label
from hyperrl.estimation.base import Estimator
from hyperrl.estimation.common import DEFAULT_MARGIN, physical_index

__all__ = ["SystemIdentification"]


class SystemIdentification(Estimator):
    """Fit the physical parameters of a window by gradient through the dynamics (see the module doc).

    Args:
        env_cfg: the env's configuration (``conf/env/*.yaml``; a run's ``config.yaml`` ``env`` entry).
        starts: starts per window (spread over the widened range of the first parameter with local minima).
        iterations: Adam steps.
        lr: Adam's learning rate on the unbounded variables.
        margin: how far beyond the training range the fit may go, as a fraction of the range's width.

    Example:
        >>> from hyperrl.envs import GyreEnv
        >>> cfg = {"name": "g", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1]}
        >>> env = GyreEnv(A_range=(0.1, 0.4), omega_range=(0.6, 3.1), batch_size=[4], seed=0)
        >>> td = env.rollout(30)
        >>> estimate = SystemIdentification(cfg).estimate(td)
        >>> bool(((estimate[:, 2] - td["params"][:, 0, 2]).abs() < 0.01).all())
        True
    """

    min_steps = 2  # one transition at least

    def __init__(
        self,
        env_cfg: Mapping[str, Any],
        *,
        starts: int = 8,
        iterations: int = 150,
        lr: float = 0.1,
        margin: float = DEFAULT_MARGIN,
    ) -> None:
        super().__init__(env_cfg)
        if starts < 1 or iterations < 0 or not lr > 0 or not margin >= 0:
            raise ValueError(
                f"SystemIdentification: need starts >= 1, iterations >= 0, lr > 0, margin >= 0; got {starts}, "
                f"{iterations}, {lr}, {margin}"
            )
        self.starts, self.iterations, self.lr, self.margin = int(starts), int(iterations), float(lr), float(margin)
        width = self.ranges[:, 1] - self.ranges[:, 0]
        self.bounds = torch.stack((self.ranges[:, 0] - margin * width, self.ranges[:, 1] + margin * width), -1)
        # The fit runs in float64: the window's env rebuilt with dtype=float64 (a keyword of every system).
        float64_cfg = {**self.env_cfg, "dtype": torch.float64}
        self.problem = identification_problem(make_env(float64_cfg, batch_size=1, seed=0))

    def _estimate_physical(self, td: TensorDictBase) -> torch.Tensor:
        observation = td["observation"].detach().to(torch.float64)
        action = td["action"].detach().to(torch.float64).clamp(-1.0, 1.0)
        batch, n_phys, starts = observation.shape[0], len(self.index), self.starts
        low, high = self.bounds[:, 0], self.bounds[:, 1]
        z = torch.logit(self.problem.start_quantiles(starts)).expand(batch, starts, n_phys).clone()
        extra = self.problem.initial_extra(observation, starts)
        with torch.enable_grad():
            z.requires_grad_(True)
            variables = [z] + ([extra.requires_grad_(True)] if extra is not None else [])
            optimizer = torch.optim.Adam(variables, lr=self.lr)
            for _ in range(self.iterations):
                theta = low + (high - low) * torch.sigmoid(z)
                loss = self.problem.loss(theta, extra, observation, action)
                optimizer.zero_grad(set_to_none=True)
                loss.sum().backward()
                optimizer.step()
            with torch.no_grad():
                theta = low + (high - low) * torch.sigmoid(z)
                loss = self.problem.loss(theta, extra, observation, action)
        best = loss.argmin(-1)
        return theta.detach()[torch.arange(batch), best]


def identification_problem(env: ParametricEnv):
    """The fitting problem ``env``'s class names (``identification_problem``), built on ``env`` (float64 for sysid).

    Raises ``ValueError`` ``<system> has no identification problem`` for a class that names none.
    """
    path = type(env).identification_problem
    if path is None:
        raise ValueError(f"{system_label(type(env))} has no identification problem (sysid)")
    return import_object(path)(env)


def full_params(env: ParametricEnv, physical: torch.Tensor) -> torch.Tensor:
    """``(..., params_dim)``: ``physical`` ``(..., n_physical)`` in their places, the task entries 0.

    The transitions fitted here do not depend on the task entries (a target, a reference value) for their
    next state, only for the costs, which the fits do not use.
    """
    full = physical.new_zeros(*physical.shape[:-1], env.params_dim)
    return full.index_copy(-1, physical_index(env).to(physical.device), physical)


class GyrePathFit:
    """One-step prediction error of the observed path of a :class:`~hyperrl.envs.GyreEnv` window."""

    def __init__(self, env: GyreEnv) -> None:
        self.env, self.max_steps = env, env.max_steps
        self.a_index = list(env.physical_params).index("A")
        self.omega_index = list(env.physical_params).index("omega")

    def start_quantiles(self, starts: int) -> torch.Tensor:
        """``[S, 2]``: where in the widened ranges the starts lie: A at the centre, omega spread evenly.

        The loss is nearly quadratic in A (the flow is linear in it) but has a local minimum in omega for
        every way ``sin(omega t)`` can match the window's few samples.
        """
        quantiles = torch.full((starts, 2), 0.5, dtype=torch.float64)
        quantiles[:, self.omega_index] = (torch.arange(starts, dtype=torch.float64) + 0.5) / starts
        return quantiles

    def initial_extra(self, observation: torch.Tensor, starts: int) -> None:
        return None

    def loss(self, theta: torch.Tensor, extra, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[B, S]``: mean squared one-step prediction error of each start ``theta`` ``[B, S, 2]``."""
        position = observation[:, None, :-1, :2]  # (B, 1, T-1, 2)
        steps = torch.round(observation[:, None, :-1, 2] * self.max_steps)
        params = full_params(self.env, theta)[..., None, :]  # (B, S, 1, params_dim)
        predicted = self.env.transition(position, steps, action[:, None, :-1], params).next_state
        return ((predicted - observation[:, None, 1:, :2]) ** 2).sum(-1).mean(-1)


class KSStateFit:
    """4D-Var of a :class:`~hyperrl.envs.KSEnv` window: the state at its start and ``nu``, from the sensors."""

    def __init__(self, env: KSEnv) -> None:
        self.env = env
        self.sensor_index = env.sensor_index.cpu()
        self.n_points = env.state_dim

    def start_quantiles(self, starts: int) -> torch.Tensor:
        """``[S, 1]``: nu spread evenly over its widened range."""
        return ((torch.arange(starts, dtype=torch.float64) + 0.5) / starts)[:, None]

    def initial_extra(self, observation: torch.Tensor, starts: int) -> torch.Tensor:
        """``[B, S, N]``: the periodic linear interpolation of the first sensor readings, for every start."""
        first = observation[:, 0]  # (B, n_sensors)
        n_sensors = first.shape[-1]
        grid = torch.arange(self.n_points, dtype=torch.float64)
        sensors = self.sensor_index.to(torch.float64)
        stride = self.n_points / n_sensors
        position = torch.remainder(grid - sensors[0], self.n_points) / stride  # in sensor spacings from sensor 0
        left = torch.floor(position).long() % n_sensors
        frac = position - torch.floor(position)
        state = (1 - frac) * first[:, left] + frac * first[:, (left + 1) % n_sensors]
        return state[:, None].expand(-1, starts, -1).clone()

    def loss(self, theta: torch.Tensor, state: torch.Tensor, observation: torch.Tensor, action: torch.Tensor):
        """``[B, S]``: mean squared misfit of the sensor readings over the window."""
        params = full_params(self.env, theta)  # (B, S, params_dim)
        misfit = [((state[..., self.sensor_index] - observation[:, None, 0]) ** 2).mean(-1)]
        for k in range(observation.shape[1] - 1):
            a = action[:, None, k].expand(*state.shape[:2], -1)
            state = self.env.transition(state, k, a, params).next_state
            misfit.append(((state[..., self.sensor_index] - observation[:, None, k + 1]) ** 2).mean(-1))
        return torch.stack(misfit, -1).mean(-1)

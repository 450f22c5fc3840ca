"""Shared machinery of the batched, parametric TorchRL environments: specs, seeding, partial resets, transitions.

A system's physics is written once, as its pure :meth:`ParametricEnv.transition`: ``(state, step_count, action,
params) -> Transition(next_state, reward, state_cost, action_cost, terminated)`` on plain tensors. The env's own
``_step`` calls it on its stored state; the planners of :mod:`hyperrl.control`, system identification and any
learner that differentiates through the physics call it on states of their own. The names are those of the
env's TensorDict keys (``"state"`` as ``reset`` takes it, ``"step_count"`` as TorchRL's ``StepCounter`` writes
it, ``"action"``, ``"params"``, and the ``"reward"``, ``"state_cost"``, ``"action_cost"`` and ``"terminated"`` a
step writes), so a transition is what a stateless TorchRL env's step would be. It takes tensors rather than a
TensorDict because its callers broadcast: a planner evaluates ``(instances, candidates)`` plans from
``(instances, 1)`` states and parameters in one call, tens of thousands of times per episode, and needs the
autograd graph of every output.
"""

from __future__ import annotations

from typing import ClassVar, NamedTuple

import torch
from tensordict import TensorDict, TensorDictBase
from torchrl.data import Bounded, Categorical, Composite, Unbounded
from torchrl.envs import EnvBase

from hyperrl.common.checks import check_range, check_seed, resolve_device

__all__ = ["ParametricEnv", "Transition"]


class Transition(NamedTuple):
    """One control step of a system from given tensors: what :meth:`ParametricEnv.transition` returns.

    ``next_state`` is ``(*lead, state_dim)``; ``reward``, ``state_cost``, ``action_cost`` and the boolean
    ``terminated`` are ``(*lead,)``, where ``lead`` is the broadcast of the leading dimensions of the state,
    the step count, the action and the parameters. ``reward = -(state_cost + action_cost)``, as a step of the
    env writes them. Build one with :meth:`of`.
    """

    next_state: torch.Tensor
    reward: torch.Tensor
    state_cost: torch.Tensor
    action_cost: torch.Tensor
    terminated: torch.Tensor

    @classmethod
    def of(
        cls,
        next_state: torch.Tensor,
        state_cost: torch.Tensor,
        action_cost: torch.Tensor,
        terminated: torch.Tensor | None = None,
    ) -> Transition:
        """The transition to ``next_state`` at these costs; ``terminated=None``: a system that never terminates.

        The costs and ``terminated`` may lack dimensions the next state has (a cost of the state alone does
        not vary over candidate actions): they are expanded to ``next_state.shape[:-1]`` (views, no copies).

        Example:
            >>> import torch
            >>> out = Transition.of(torch.zeros(4, 3, 2), torch.ones(4, 1), torch.full((4, 3), 0.5))
            >>> out.reward.shape, out.reward[0, 0].item(), out.terminated.any().item()
            (torch.Size([4, 3]), -1.5, False)
        """
        lead = next_state.shape[:-1]
        reward = -(state_cost + action_cost)
        if terminated is None:
            terminated = torch.zeros(lead, dtype=torch.bool, device=next_state.device)
        return cls(
            next_state, reward.expand(lead), state_cost.expand(lead), action_cost.expand(lead), terminated.expand(lead)
        )


class ParametricEnv(EnvBase):
    """Base of every system: :class:`~hyperrl.envs.KSEnv`, :class:`~hyperrl.envs.GyreEnv`, and a user's own.

    Internal state is stored flat, ``(B, ...)`` with ``B = prod(batch_size)`` (1 for ``batch_size=[]``),
    so that partial resets are plain row indexing. A subclass (the contract, ``docs/own-system.md``) sets
    ``obs_dim``, ``params_dim``, ``action_dim``, ``state_dim``, ``param_names`` and ``max_steps``, takes each
    parameter's range as a keyword ``<name>_range``, and implements :meth:`_sample_params`,
    :meth:`_reset_rows`, :meth:`_observe`, :meth:`_shared_states` and :meth:`_step` (returning
    :meth:`_pack_step`). A system whose physics can be written as a pure function also implements
    :meth:`transition` and lets :meth:`_step` call it: planning (:mod:`hyperrl.control`) needs one. The class
    attributes below tell the library the rest (map axes, physical parameters, planning model).

    TensorDict keys: ``"observation"`` (what the agent measures), ``"params"`` (mu), ``"action"``,
    ``"reward"``, ``"done"``/``"terminated"``/``"truncated"``, and the two parts of the reward,
    ``"state_cost"`` and ``"action_cost"`` (reward = -state_cost - action_cost).
    """

    batch_locked = True
    obs_dim: int
    params_dim: int
    action_dim: int
    param_names: tuple[str, ...]

    # What the library needs to know about a system, declared by its class (docs/own-system.md).
    #: The short name ``system:`` takes in an env yaml (``"ks"``); ``None``: the class is named by import path.
    system_name: ClassVar[str | None] = None
    #: The default generalization map (``python -m hyperrl.evaluate``): ``((name, low, high), (name, low, high))``;
    #: ``None``: the first two parameters over their training ranges.
    map_axes: ClassVar[tuple[tuple[str, float, float], tuple[str, float, float]] | None] = None
    #: Episodes per cell of a generalization map, by default.
    map_episodes_per_cell: ClassVar[int] = 16
    #: The names in ``param_names`` that are physical (to be estimated), as opposed to task choices such as a target.
    physical_params: tuple[str, ...] = ()
    #: Import path of the planning model of :mod:`hyperrl.control` (a subclass of
    #: :class:`hyperrl.control.models.TransitionModel`: the planner's settings and helpers for this system);
    #: ``None``: the generic one, for a system with a :meth:`transition`.
    planning_model: ClassVar[str | None] = None
    #: Import path of the system-identification problem of :mod:`hyperrl.estimation` (a class built as
    #: ``cls(env)``, with ``start_quantiles``, ``initial_extra`` and ``loss``); ``None``: no ``sysid``.
    identification_problem: ClassVar[str | None] = None
    #: Import path of a function ``(env_cfg, policies, max_steps) -> {name: Figure}`` drawing example rollouts
    #: (``python -m hyperrl.evaluate``); ``None``: no rollout figures.
    rollout_figures: ClassVar[str | None] = None
    #: SHAC's default window (``agent.window: null``): the steps an actor step differentiates through, chosen from
    #: the gradient's health at initialisation (``docs/results/cpu-quick/shac/gradient-health/``): the longest
    #: window whose gradient norm still grows no faster than about ``h^2``.
    shac_window: ClassVar[int] = 16
    #: Whether an episode can end before ``max_steps`` (``terminated``, e.g. the gyre's particle reaching its goal):
    #: the optimality gap's tables then report each controller's reach rate (``python -m hyperrl.control``).
    terminates: ClassVar[bool] = False

    def __init__(
        self,
        *,
        batch_size: torch.Size | list[int] | tuple[int, ...] | int | None = None,
        device: torch.device | str | None = "cpu",
        seed: int | None = None,
        dtype: torch.dtype = torch.float32,
    ) -> None:
        if isinstance(batch_size, int):
            batch_size = [batch_size]
        batch_size = torch.Size([] if batch_size is None else batch_size)
        if any(b < 1 for b in batch_size):
            raise ValueError(f"{type(self).__name__}: batch_size entries must be >= 1, got {list(batch_size)}")
        device = resolve_device(device)
        super().__init__(batch_size=batch_size, device=device)
        self.dtype = dtype
        self.n_envs = max(1, batch_size.numel())
        self._rng = torch.Generator(device=device)
        self._rng_state_at_reset = self._rng.get_state()
        self._step_count = torch.zeros(self.n_envs, dtype=torch.long, device=device)
        self._params = torch.zeros(self.n_envs, self.params_dim, dtype=dtype, device=device)
        self._make_specs()
        if seed is None:
            # Draw from the global RNG so that torch.manual_seed still makes runs reproducible.
            seed = int(torch.randint(0, 2**62, (), dtype=torch.int64).item())
        self.set_seed(seed)

    # ------------------------------------------------------------------ specs
    def _make_specs(self) -> None:
        bs, dt = self.batch_size, self.dtype
        self.observation_spec = Composite(
            observation=Unbounded(shape=(*bs, self.obs_dim), dtype=dt, device=self.device),
            params=Unbounded(shape=(*bs, self.params_dim), dtype=dt, device=self.device),
            state_cost=Unbounded(shape=(*bs, 1), dtype=dt, device=self.device),
            action_cost=Unbounded(shape=(*bs, 1), dtype=dt, device=self.device),
            shape=bs,
            device=self.device,
        )
        self.action_spec = Bounded(low=-1.0, high=1.0, shape=(*bs, self.action_dim), dtype=dt, device=self.device)
        self.reward_spec = Unbounded(shape=(*bs, 1), dtype=dt, device=self.device)
        self.done_spec = Composite(
            {
                key: Categorical(2, shape=(*bs, 1), dtype=torch.bool, device=self.device)
                for key in ("done", "terminated", "truncated")
            },
            shape=bs,
            device=self.device,
        )

    # ------------------------------------------------------------------ seeding / sampling
    def _set_seed(self, seed: int | None) -> None:
        # Checked here, before TorchRL's seed chain (numpy) turns a negative seed into a nameless error.
        self._rng.manual_seed(check_seed(int(seed), f"{type(self).__name__}: seed") % 2**63)

    def get_rng_state(self) -> torch.Tensor:
        """State of the env's private generator (for checkpoints)."""
        return self._rng.get_state()

    def set_rng_state(self, state: torch.Tensor) -> None:
        self._rng.set_state(state.cpu())

    def rng_state_at_last_reset(self) -> torch.Tensor:
        """The generator's state just before the last reset that started episodes (for checkpoints).

        Restoring it and resetting the same rows again replays that reset: the same parameters and
        initial states, hence the same env state.
        """
        return self._rng_state_at_reset

    def _uniform(self, n: int, bounds: tuple[float, float]) -> torch.Tensor:
        low, high = bounds
        u = torch.rand(n, generator=self._rng, device=self.device, dtype=self.dtype)
        return low + (high - low) * u

    @staticmethod
    def _range(name: str, value, owner: str) -> tuple[float, float]:
        return check_range(name, value, owner)

    # ------------------------------------------------------------------ reset
    def _flat(self, td: TensorDictBase, key: str, width: int) -> torch.Tensor | None:
        value = td.get(key, None)
        if value is None:
            return None
        value = torch.as_tensor(value, device=self.device).to(self.dtype)
        if value.numel() != self.n_envs * width:
            raise ValueError(
                f"{type(self).__name__}.reset: '{key}' must have shape {(*self.batch_size, width)}, "
                f"got {tuple(value.shape)}"
            )
        value = value.reshape(self.n_envs, width)
        if not torch.isfinite(value).all():
            raise ValueError(f"{type(self).__name__}.reset: '{key}' contains non-finite values")
        return value

    def _reset(self, tensordict: TensorDictBase | None = None, **kwargs) -> TensorDictBase:
        rows = torch.arange(self.n_envs, device=self.device)
        params = state = None
        if tensordict is not None:
            mask = tensordict.get("_reset", None)
            if mask is not None:
                rows = rows[mask.reshape(self.n_envs)]
            params = self._flat(tensordict, "params", self.params_dim)
            state = self._flat(tensordict, "state", self.state_dim)
        if rows.numel():
            self._rng_state_at_reset = self._rng.get_state()
            self._step_count[rows] = 0
            given_params = None if params is None else params[rows]
            self._params[rows] = given_params if given_params is not None else self._sample_params(rows.numel())
            self._reset_rows(rows, None if state is None else state[rows])
        zeros = torch.zeros(*self.batch_size, 1, dtype=self.dtype, device=self.device)
        falses = torch.zeros(*self.batch_size, 1, dtype=torch.bool, device=self.device)
        return TensorDict(
            {
                "observation": self._observe(),
                "params": self._params.reshape(*self.batch_size, self.params_dim).clone(),
                "state_cost": zeros,
                "action_cost": zeros.clone(),
                "done": falses,
                "terminated": falses.clone(),
                "truncated": falses.clone(),
            },
            batch_size=self.batch_size,
            device=self.device,
        )

    # ------------------------------------------------------------------ step helpers
    def _action(self, tensordict: TensorDictBase) -> torch.Tensor:
        action = tensordict.get("action")
        if action.shape != (*self.batch_size, self.action_dim):
            raise ValueError(
                f"{type(self).__name__}.step: action must have shape {(*self.batch_size, self.action_dim)}, "
                f"got {tuple(action.shape)}"
            )
        return action.to(self.dtype).reshape(self.n_envs, self.action_dim).clamp(-1.0, 1.0)

    def _pack_step(
        self,
        state_cost: torch.Tensor,
        action_cost: torch.Tensor,
        terminated: torch.Tensor,
        truncated: torch.Tensor,
    ) -> TensorDictBase:
        bs = self.batch_size
        # contiguous(): a transition may hand over expanded views (Transition.of), which a TensorDict entry that
        # is later written into in place must not be; for the usual full tensors it is a no-op.
        terminated = terminated.reshape(*bs, 1).contiguous()
        truncated = truncated.reshape(*bs, 1) & ~terminated
        state_cost = state_cost.reshape(*bs, 1).contiguous()
        action_cost = action_cost.reshape(*bs, 1).contiguous()
        return TensorDict(
            {
                "observation": self._observe(),
                "params": self._params.reshape(*bs, self.params_dim).clone(),
                "state_cost": state_cost,
                "action_cost": action_cost,
                "reward": -(state_cost + action_cost),
                "done": terminated | truncated,
                "terminated": terminated,
                "truncated": truncated,
            },
            batch_size=bs,
            device=self.device,
        )

    # ------------------------------------------------------------------ the pure transition
    def transition(
        self,
        state: torch.Tensor,
        step_count: torch.Tensor | int,
        action: torch.Tensor,
        params: torch.Tensor,
    ) -> Transition:
        """One control step from ``state`` at step ``step_count`` with ``action`` under ``params``: a pure function.

        ``state`` ``(*lead, state_dim)``, ``step_count`` (the steps taken so far in the episode: an ``int`` or
        a tensor ``(*lead,)``), ``action`` ``(*lead, action_dim)`` inside ``[-1, 1]`` (the env clips before it
        calls this; other callers keep their actions in the box) and ``params`` ``(*lead, params_dim)``
        broadcast against each other. Nothing of the env changes, the result is differentiable in every
        input, and :meth:`_step` gives bit for bit the same next state, costs and termination as this does
        on the env's own state. A system without a transition raises ``NotImplementedError``
        (:meth:`has_transition` says which).
        """
        raise NotImplementedError(f"{type(self).__name__} has no transition")

    def observe(self, state: torch.Tensor, step_count: torch.Tensor | int, params: torch.Tensor) -> torch.Tensor:
        """What the agent measures of ``state`` at step ``step_count`` under ``params``: a pure function.

        ``(*lead, state_dim)`` states (with a ``step_count`` and ``params`` that broadcast against them) give
        ``(*lead, obs_dim)`` observations, differentiable in the state: the env's ``"observation"`` is this of
        its own state, bit for bit. A learner that differentiates through :meth:`transition` needs it
        (:meth:`has_observe`); a system without one raises ``NotImplementedError``.
        """
        raise NotImplementedError(f"{type(self).__name__} has no pure observation function")

    @classmethod
    def has_observe(cls) -> bool:
        """Whether the class implements :meth:`observe`."""
        return cls.observe is not ParametricEnv.observe

    @classmethod
    def has_transition(cls) -> bool:
        """Whether the class implements :meth:`transition`.

        Example:
            >>> from hyperrl.envs import GyreEnv
            >>> GyreEnv.has_transition(), ParametricEnv.has_transition()
            (True, False)
        """
        return cls.transition is not ParametricEnv.transition

    # ------------------------------------------------------------------ common random numbers
    @torch.no_grad()
    def shared_starts(self, params: torch.Tensor) -> TensorDictBase:
        """Episode starts for ``params`` ``(cells, episodes, params_dim)`` sharing their randomness across cells.

        Episode ``k`` of every cell uses the same random draws (from this env's generator): the entries of
        ``params`` that are NaN are filled from one draw per episode index, and so is the initial state
        (the KS state before its burn-in, the gyre's start). Maps over mu then compare every cell on the
        same episodes, and a cell evaluated alone sees exactly the starts it sees inside a larger grid.
        Returns ``TensorDict(params=..., state=...)`` of batch ``(cells, episodes)``, ready for
        ``reset(td.reshape(-1))`` on an env of batch ``cells * episodes``.
        """
        cells, episodes, width = params.shape
        if width != self.params_dim:
            raise ValueError(f"{type(self).__name__}.shared_starts: params must end in {self.params_dim}")
        params = params.to(device=self.device, dtype=self.dtype)
        drawn = self._sample_params(episodes).expand(cells, episodes, width)
        params = torch.where(torch.isnan(params), drawn, params)
        state = self._shared_states(params.reshape(cells * episodes, width), cells, episodes)
        return TensorDict(
            {"params": params, "state": state.reshape(cells, episodes, self.state_dim)},
            batch_size=[cells, episodes],
            device=self.device,
        )

    # ------------------------------------------------------------------ for subclasses
    state_dim: int

    def _shared_states(self, params: torch.Tensor, cells: int, episodes: int) -> torch.Tensor:
        """Initial states ``(cells * episodes, state_dim)`` whose random part depends on the episode index only."""
        raise NotImplementedError

    def _sample_params(self, n: int) -> torch.Tensor:
        raise NotImplementedError

    def _reset_rows(self, rows: torch.Tensor, state: torch.Tensor | None) -> None:
        raise NotImplementedError

    def _observe(self) -> torch.Tensor:
        raise NotImplementedError

    @property
    def params(self) -> TensorDictBase:
        """The current parameters by name, e.g. ``env.params["nu"]``."""
        p = self._params.reshape(*self.batch_size, self.params_dim)
        return TensorDict({n: p[..., i] for i, n in enumerate(self.param_names)}, batch_size=self.batch_size)

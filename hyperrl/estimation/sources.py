"""What the policy sees as mu: TorchRL transforms that rewrite the physical entries of ``params``.

Each transform keeps the true vector under ``true_params`` and writes what the policy is to see under
``params``. The env itself never reads ``params`` back while stepping (it keeps its own copy of mu), so the
dynamics always run with the true mu. At a reset with a given start (``env.reset(td)``, as the grids do),
``true_params`` in ``td`` wins over ``params``: resetting from a transformed rollout's own output never
feeds the rewritten values to the dynamics.
"""

from __future__ import annotations

import math

import torch
from tensordict import TensorDictBase
from torchrl.data import Composite, Unbounded
from torchrl.envs import Transform

from hyperrl.estimation.base import Estimator, window_tensordict
from hyperrl.estimation.common import nominal_params, physical_index, training_ranges

__all__ = ["ParamsSource", "NominalParams", "NoisyParams", "EstimatedParams"]


class ParamsSource(Transform):
    """Base of the transforms: bookkeeping of rows, resets and the two keys; subclasses say what is seen.

    Subclasses implement :meth:`_start` (rows that begin an episode) and :meth:`_seen` (what the policy sees,
    ``(n_envs, params_dim)`` from the true ``(n_envs, params_dim)``), and may implement :meth:`_advance`
    (after each step, from the step's input and output).
    """

    def __init__(self, starts: bool = True) -> None:
        super().__init__(in_keys=["params"], out_keys=["params", "true_params"])
        self.starts = bool(starts)
        self._ready = False

    # ------------------------------------------------------------------ the env's constants, on first use
    def _setup(self) -> None:
        env = self.parent.base_env
        self.n_envs = max(1, env.batch_size.numel())
        self.params_dim = env.params_dim
        self.index = physical_index(env).to(env.device)
        self.ranges = training_ranges(env).to(device=env.device, dtype=env.dtype)
        self.nominal = nominal_params(env).to(device=env.device, dtype=env.dtype)
        self._ready = True

    # ------------------------------------------------------------------ specs
    def transform_observation_spec(self, observation_spec: Composite) -> Composite:
        observation_spec["true_params"] = observation_spec["params"].clone()
        return observation_spec

    def transform_state_spec(self, state_spec: Composite) -> Composite:
        # TransformedEnv.reset(td) keeps only the reset flags and the state keys of td. Declaring the start
        # (params, true_params, the env's state) as state keys lets a grid reset a transformed env to chosen mu
        # and initial states, as it resets the bare env. A training collector does not need it (starts=False):
        # its batches then hold exactly the env's keys and true_params.
        env = self.parent.base_env if self.parent is not None else None
        if env is not None and self.starts:
            for key, width in (("params", env.params_dim), ("true_params", env.params_dim), ("state", env.state_dim)):
                state_spec[key] = Unbounded(shape=(*env.batch_size, width), dtype=env.dtype, device=env.device)
        return state_spec

    # ------------------------------------------------------------------ the TorchRL hooks
    def _reset_env_preprocess(self, tensordict: TensorDictBase | None) -> TensorDictBase | None:
        if tensordict is not None and "true_params" in tensordict.keys():
            tensordict = tensordict.clone(False)
            tensordict.set("params", tensordict.get("true_params"))
            tensordict.del_("true_params")
        return tensordict

    def _reset(self, tensordict: TensorDictBase, tensordict_reset: TensorDictBase) -> TensorDictBase:
        if not self._ready:
            self._setup()
        true = tensordict_reset.get("params")
        flat = true.reshape(self.n_envs, self.params_dim)
        mask = tensordict.get("_reset", None) if tensordict is not None else None
        rows = torch.ones(self.n_envs, dtype=torch.bool, device=flat.device)
        if mask is not None:
            rows = mask.reshape(self.n_envs).to(flat.device)
        self._start(rows, flat, tensordict_reset)
        return self._write(tensordict_reset, flat)

    def _step(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase) -> TensorDictBase:
        flat = next_tensordict.get("params").reshape(self.n_envs, self.params_dim)
        self._advance(tensordict, next_tensordict, flat)
        return self._write(next_tensordict, flat)

    def _call(self, next_tensordict: TensorDictBase) -> TensorDictBase:
        return next_tensordict

    def _write(self, td: TensorDictBase, true_flat: torch.Tensor) -> TensorDictBase:
        true = td.get("params")
        seen = self._seen(true_flat).to(true.dtype).reshape(true.shape)
        td.set("true_params", true)
        td.set("params", seen)
        return td

    # ------------------------------------------------------------------ for subclasses
    def _start(self, rows: torch.Tensor, true: torch.Tensor, tensordict_reset: TensorDictBase) -> None:
        """Rows (a bool mask) begin an episode with the true params ``true`` ``(n_envs, params_dim)``."""

    def _advance(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase, true: torch.Tensor) -> None:
        """One step happened: ``tensordict`` holds its input (observation, action), ``next_tensordict`` its output."""

    def _seen(self, true: torch.Tensor) -> torch.Tensor:
        raise NotImplementedError

    def _with_physical(self, true: torch.Tensor, physical: torch.Tensor) -> torch.Tensor:
        seen = true.clone()
        seen[:, self.index] = physical.to(true.dtype)
        return seen


class NominalParams(ParamsSource):
    """The policy sees the centre of the env's training range for every physical parameter.

    ``starts`` (here and in the other transforms): whether ``env.reset(td)`` takes chosen ``params`` and
    ``state`` (default; what the grids need) or only the reset flags (a training collector's env).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from hyperrl.envs import GyreEnv
        >>> env = TransformedEnv(GyreEnv(A_range=(0.1, 0.4), batch_size=[2], seed=0), NominalParams())
        >>> td = env.reset()
        >>> td["params"][:, 2].tolist(), td["true_params"][:, 2].tolist() != [0.25, 0.25]
        ([0.25, 0.25], True)
    """

    def _seen(self, true: torch.Tensor) -> torch.Tensor:
        return self._with_physical(true, self.nominal.expand(true.shape[0], -1))


class NoisyParams(ParamsSource):
    """The policy sees the true physical parameters plus Gaussian noise drawn once per episode.

    ``sigma`` is a fraction of each parameter's training-range width. The noise has its own generator
    (``seed``), so an evaluation under noise is reproducible and leaves the env's random stream as it is;
    ``sigma=0`` shows the true values exactly.

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from hyperrl.envs import KSEnv
        >>> env = TransformedEnv(KSEnv(nu_range=(-0.25, 0.25), batch_size=[3], seed=0, burn_in=1.0), NoisyParams(0.1))
        >>> td = env.rollout(2)
        >>> bool((td["params"][:, 0, 1] == td["params"][:, 1, 1]).all())  # the same noise all episode
        True
    """

    def __init__(self, sigma: float, seed: int = 0, starts: bool = True) -> None:
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"NoisyParams: sigma must be a finite number >= 0, got {sigma}")
        super().__init__(starts=starts)
        self.sigma = float(sigma)
        self.seed = int(seed)

    def _setup(self) -> None:
        super()._setup()
        device = self.nominal.device
        self._generator = torch.Generator(device=device)
        self._generator.manual_seed(self.seed)
        self._noise = torch.zeros(self.n_envs, len(self.index), dtype=self.nominal.dtype, device=device)
        self._scale = self.sigma * (self.ranges[:, 1] - self.ranges[:, 0])

    def _start(self, rows: torch.Tensor, true: torch.Tensor, tensordict_reset: TensorDictBase) -> None:
        # Drawn for every row, kept for the resetting ones: the stream does not depend on which rows reset.
        draw = torch.randn(self._noise.shape, generator=self._generator, dtype=self._noise.dtype, device=rows.device)
        self._noise = torch.where(rows[:, None], draw * self._scale, self._noise)

    def _seen(self, true: torch.Tensor) -> torch.Tensor:
        if self.sigma == 0:
            return true.clone()
        return self._with_physical(true, true[:, self.index] + self._noise)


class EstimatedParams(ParamsSource):
    """The policy sees ``estimator``'s estimate from the episode's last ``window`` observations and actions.

    A rolling buffer of the last ``window`` (observation, action) pairs of each row lives in the transform.
    A row is first estimated on the step its buffer fills, and re-estimated every ``every`` steps of the env's
    clock after that (all due rows in one batched call: rows whose episodes restart at different steps do not
    spread the estimates over every step); until its first estimate a row sees the nominal parameters (the
    centre of the training range). The
    latest estimate of every row is kept as ``estimates`` and its history as ``history`` (for the accuracy plots
    when ``record=True``).

    Example:
        >>> from torchrl.envs import TransformedEnv
        >>> from hyperrl.envs import GyreEnv
        >>> from hyperrl.estimation import SystemIdentification
        >>> cfg = {"name": "g", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1]}
        >>> sysid = SystemIdentification(cfg, iterations=20)
        >>> env = TransformedEnv(GyreEnv(A_range=(0.1, 0.4), omega_range=(0.6, 3.1), batch_size=[2], seed=0),
        ...                      EstimatedParams(sysid, window=5, every=5))
        >>> env.rollout(8)["params"].shape
        torch.Size([2, 8, 4])
    """

    def __init__(
        self,
        estimator: Estimator,
        window: int | None = None,
        every: int = 1,
        record: bool = False,
        starts: bool = True,
    ) -> None:
        window = window if window is not None else estimator.window
        least = max(1, estimator.min_steps)
        if window is None or int(window) < least:
            raise ValueError(f"EstimatedParams: window must be an integer >= {least}, got {window}")
        if estimator.window is not None and estimator.window != window:
            raise ValueError(f"EstimatedParams: the estimator reads windows of {estimator.window} steps, not {window}")
        if int(every) < 1:
            raise ValueError(f"EstimatedParams: every must be an integer >= 1, got {every}")
        super().__init__(starts=starts)
        self.estimator = estimator
        self.window = int(window)
        self.every = int(every)
        self.record = record
        self.history: list[torch.Tensor] = []

    def _setup(self) -> None:
        super()._setup()
        env = self.parent.base_env
        n, w = self.n_envs, self.window
        self._observations = torch.zeros(n, w, env.obs_dim, dtype=env.dtype, device=env.device)
        self._actions = torch.zeros(n, w, env.action_dim, dtype=env.dtype, device=env.device)
        self._last_observation = torch.zeros(n, env.obs_dim, dtype=env.dtype, device=env.device)
        self._count = torch.zeros(n, dtype=torch.long, device=env.device)
        self._clock = 0
        self.estimates = self.nominal.expand(n, -1).clone()

    def _start(self, rows: torch.Tensor, true: torch.Tensor, tensordict_reset: TensorDictBase) -> None:
        observation = tensordict_reset.get("observation").reshape(self.n_envs, -1)
        self._last_observation = torch.where(rows[:, None], observation, self._last_observation)
        self._count = torch.where(rows, torch.zeros_like(self._count), self._count)
        if bool(rows.all()):  # a full reset restarts the clock: the same start gives the same estimates
            self._clock = 0
        self.estimates = torch.where(rows[:, None], self.nominal.expand_as(self.estimates), self.estimates)

    def _advance(self, tensordict: TensorDictBase, next_tensordict: TensorDictBase, true: torch.Tensor) -> None:
        action = tensordict.get("action").reshape(self.n_envs, -1).to(self._actions.dtype).clamp(-1.0, 1.0)
        self._observations = torch.cat((self._observations[:, 1:], self._last_observation[:, None]), dim=1)
        self._actions = torch.cat((self._actions[:, 1:], action[:, None]), dim=1)
        self._last_observation = next_tensordict.get("observation").reshape(self.n_envs, -1)
        self._count += 1
        self._clock += 1
        due = (self._count == self.window) | ((self._count > self.window) & (self._clock % self.every == 0))
        if due.any():
            rows = due.nonzero().squeeze(-1)
            params = true[rows].clone()
            params[:, self.index] = math.nan
            window = window_tensordict(self._observations[rows], self._actions[rows], params)
            estimate = self.estimator.estimate(window)[:, self.index].to(self.estimates.dtype)
            self.estimates[rows] = estimate
        if self.record:
            self.history.append(self.estimates.clone())

    def _seen(self, true: torch.Tensor) -> torch.Tensor:
        return self._with_physical(true, self.estimates)

"""UP-OSI's online system identification (Yu et al. 2017): a network from a window of (observation, action) to mu.

Trained by regression on batched simulated rollouts with the physical parameters drawn uniformly over the
training range widened by ``margin`` of its width on each side, acting with uniform random actions and,
optionally, a given policy's actions (with exploration noise). The file ``estimator.pt`` holds tensors and
plain values only, in the style of ``actor.pt``, and loads with ``torch.load(..., weights_only=True)``
(:func:`hyperrl.common.files.load_plain`).
"""

from __future__ import annotations

import logging
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict import TensorDictBase
from torch import nn
from torchrl.modules import MLP
from tqdm.auto import tqdm

from hyperrl.common.files import load_plain, save_atomically
from hyperrl.envs import make_env
from hyperrl.estimation.base import Estimator
from hyperrl.estimation.common import DEFAULT_MARGIN, physical_index, widened_config

__all__ = ["LearnedEstimator", "fit_estimator", "simulate_windows", "ESTIMATOR_FILE", "ESTIMATOR_FORMAT"]

log = logging.getLogger(__name__)
ESTIMATOR_FILE = "estimator.pt"
ESTIMATOR_FORMAT = 1  # bump when the record's layout changes; load refuses other versions


class LearnedEstimator(Estimator):
    """An MLP from the flattened, normalised window of ``window`` (observation, action) pairs to mu.

    The output is the physical parameters scaled to ``[-1, 1]`` over the widened range (``bounds``).

    Example:
        >>> cfg = {"name": "g", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1], "max_steps": 40}
        >>> estimator = fit_estimator(cfg, window=5, episodes=16, epochs=2, hidden=(16,), progress=False)
        >>> from hyperrl.envs import make_env
        >>> env = make_env(cfg, batch_size=3, seed=1)
        >>> estimator.estimate(env.rollout(5, break_when_any_done=False)).shape
        torch.Size([3, 4])
    """

    def __init__(
        self,
        env_cfg: Mapping[str, Any],
        window: int,
        hidden: tuple[int, ...] = (128, 128),
        margin: float = DEFAULT_MARGIN,
    ) -> None:
        super().__init__(env_cfg)
        if not (isinstance(window, int) and window >= 1):
            raise ValueError(f"LearnedEstimator: window must be an integer >= 1, got {window}")
        self.window = window
        self.hidden = tuple(int(h) for h in hidden)
        self.margin = float(margin)
        width = self.ranges[:, 1] - self.ranges[:, 0]
        self.bounds = torch.stack((self.ranges[:, 0] - margin * width, self.ranges[:, 1] + margin * width), -1)
        # Each step: the observation, its change to the next step (a velocity: what the parameters act on),
        # the action. The network need not learn to difference raw positions itself.
        self.step_dim = 2 * self.env.obs_dim + self.env.action_dim
        self.net = MLP(in_features=window * self.step_dim, out_features=len(self.index), num_cells=list(self.hidden))
        self.input_mean = torch.zeros(self.step_dim)
        self.input_std = torch.ones(self.step_dim)
        self.info: dict[str, Any] = {}

    # ------------------------------------------------------------------ the map
    def features(self, observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[B, window * step_dim]``: the normalised (observation, clamped action) pairs, flattened."""
        return ((self.steps(observation, action) - self.input_mean) / self.input_std).flatten(-2)

    @staticmethod
    def steps(observation: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """``[B, T, step_dim]``: (observation, change to the next observation (0 at the last), clamped action)."""
        observation = observation.float()
        change = torch.cat((observation[:, 1:] - observation[:, :-1], torch.zeros_like(observation[:, :1])), 1)
        return torch.cat((observation, change, action.float().clamp(-1.0, 1.0)), -1)

    def to_unit(self, physical: torch.Tensor) -> torch.Tensor:
        low, high = self.bounds[:, 0].float(), self.bounds[:, 1].float()
        return 2 * (physical.float() - low) / (high - low) - 1

    def from_unit(self, unit: torch.Tensor) -> torch.Tensor:
        low, high = self.bounds[:, 0].float(), self.bounds[:, 1].float()
        return low + (unit + 1) * (high - low) / 2

    @torch.no_grad()
    def _estimate_physical(self, td: TensorDictBase) -> torch.Tensor:
        self.net.eval()
        return self.from_unit(self.net(self.features(td["observation"], td["action"])))

    # ------------------------------------------------------------------ the file
    def record(self) -> dict[str, Any]:
        """The ``estimator.pt`` record: tensors and plain values only."""
        return {
            "format": ESTIMATOR_FORMAT,
            "kind": "learned_estimator",
            "env": self.env_cfg,
            "window": self.window,
            "hidden": list(self.hidden),
            "margin": self.margin,
            "physical_params": list(self.env.physical_params),
            "input_mean": self.input_mean.clone(),
            "input_std": self.input_std.clone(),
            "state_dict": {k: v.detach().cpu().clone() for k, v in self.net.state_dict().items()},
            **self.info,
        }

    def save(self, path: str | Path) -> None:
        """Write the record atomically (:func:`hyperrl.common.files.save_atomically`: temporary file, fsync, rename)."""
        save_atomically(self.record(), Path(path))

    @classmethod
    def load(cls, path: str | Path) -> LearnedEstimator:
        """Read an ``estimator.pt`` (or the folder holding one) with :func:`hyperrl.common.files.load_plain`.

        ``weights_only=True``: a file holding anything but tensors and plain values is refused, before any of
        its objects is built, with a one-line ``ValueError``, as a damaged one is.
        """
        path = Path(path)
        if path.is_dir():
            path = path / ESTIMATOR_FILE
        if not path.is_file():
            raise FileNotFoundError(f"no estimator file at {path}")
        record = load_plain(path, "a hyperrl estimator file")
        if not isinstance(record, dict) or record.get("format") != ESTIMATOR_FORMAT:
            found = record.get("format") if isinstance(record, dict) else type(record).__name__
            raise ValueError(f"{path} has estimator format {found!r}; this version of hyperrl reads {ESTIMATOR_FORMAT}")
        estimator = cls(record["env"], int(record["window"]), tuple(record["hidden"]), float(record["margin"]))
        estimator.net.load_state_dict(record["state_dict"])
        estimator.input_mean, estimator.input_std = record["input_mean"], record["input_std"]
        skip = {"format", "kind", "env", "window", "hidden", "margin", "physical_params", "input_mean", "input_std"}
        estimator.info = {k: v for k, v in record.items() if k not in skip | {"state_dict"}}
        return estimator


# ---------------------------------------------------------------------------- data
@torch.no_grad()
def simulate_windows(
    env_cfg: Mapping[str, Any],
    window: int,
    episodes: int,
    *,
    seed: int,
    margin: float = DEFAULT_MARGIN,
    policy=None,
    policy_fraction: float = 0.5,
    noise: float = 0.1,
    windows_per_episode: int = 8,
    max_steps: int | None = None,
) -> dict[str, torch.Tensor]:
    """Windows of simulated episodes, mu drawn over the widened range: ``observation``, ``action``, ``params``.

    ``episodes`` episodes run in one batched rollout (of ``max_steps``, the env's length by default); with a
    ``policy``, ``policy_fraction`` of them act by it plus Gaussian noise ``noise``, the others uniformly at
    random. From each episode ``windows_per_episode`` windows start at random steps; a window that would cross
    an episode's end is left out. Returns tensors of shape ``[n, window, ...]`` (``params`` ``[n, params_dim]``).
    """
    generator = torch.Generator().manual_seed(seed)
    env = make_env(widened_config(env_cfg, margin), batch_size=episodes, seed=seed, max_steps=max_steps)
    low, high = env.action_spec.space.low, env.action_spec.space.high
    with_policy = torch.rand(episodes, generator=generator) < (policy_fraction if policy is not None else 0.0)

    def act(td: TensorDictBase) -> TensorDictBase:
        shape = (episodes, env.action_dim)
        action = low + (high - low) * torch.rand(shape, generator=generator)
        if with_policy.any():
            acted = policy(td.clone())["action"] + noise * torch.randn(shape, generator=generator)
            action = torch.where(with_policy[:, None], acted.clamp(low, high), action)
        td.set("action", action)
        return td

    rollout = env.rollout(env.max_steps, act, auto_reset=False, tensordict=env.reset(), break_when_any_done=False)
    steps = rollout.shape[1]
    if steps < window:
        raise ValueError(f"episodes of {steps} steps are shorter than the window of {window}")
    start = torch.randint(0, steps - window + 1, (episodes, windows_per_episode), generator=generator)
    offsets = start[..., None] + torch.arange(window)  # (E, k, W)
    rows = torch.arange(episodes)[:, None, None].expand_as(offsets)
    done = rollout["next", "done"].squeeze(-1).long()
    # The observation after a done is the next episode's first one: a window holds no done before its last step.
    before = torch.cat((torch.zeros(episodes, 1, dtype=torch.long), torch.cumsum(done, dim=1)), dim=1)
    valid = before[rows[..., 0], offsets[..., -1]] == before[rows[..., 0], offsets[..., 0]]
    rows, offsets, valid = rows.reshape(-1, window), offsets.reshape(-1, window), valid.reshape(-1)
    rows, offsets = rows[valid], offsets[valid]
    return {
        "observation": rollout["observation"][rows, offsets],
        "action": rollout["action"][rows, offsets].clamp(-1.0, 1.0),
        "params": rollout["params"][rows[:, 0], offsets[:, 0]],
    }


# ---------------------------------------------------------------------------- training
def fit_estimator(
    env_cfg: Mapping[str, Any],
    window: int,
    *,
    episodes: int = 4096,
    epochs: int = 40,
    hidden: tuple[int, ...] = (128, 128),
    lr: float = 1e-3,
    batch_size: int = 256,
    margin: float = DEFAULT_MARGIN,
    policy=None,
    policy_name: str | None = None,
    seed: int = 0,
    windows_per_episode: int = 16,
    max_steps: int | None = None,
    progress: bool = True,
) -> LearnedEstimator:
    """Train a :class:`LearnedEstimator` on simulated windows (see :func:`simulate_windows`); 10 % held out.

    The held-out mean absolute error per physical parameter is kept in ``estimator.info["validation_mae"]``.
    """
    estimator = LearnedEstimator(env_cfg, window, hidden, margin)
    if not (episodes >= 2 and epochs >= 1):
        raise ValueError(f"fit_estimator: need episodes >= 2 and epochs >= 1, got {episodes}, {epochs}")
    data = simulate_windows(
        env_cfg, window, episodes, seed=seed, margin=margin, policy=policy,
        windows_per_episode=windows_per_episode, max_steps=max_steps,
    )  # fmt: skip
    steps = estimator.steps(data["observation"], data["action"])
    estimator.input_mean = steps.mean((0, 1))
    estimator.input_std = steps.std((0, 1)).clamp(min=1e-6)
    index = physical_index(estimator.env)
    inputs = estimator.features(data["observation"], data["action"])
    targets = estimator.to_unit(data["params"][:, index])
    generator = torch.Generator().manual_seed(seed + 1)
    order = torch.randperm(len(inputs), generator=generator)
    n_val = max(1, len(inputs) // 10)
    val, train = order[:n_val], order[n_val:]
    torch.manual_seed(seed)
    net = estimator.net
    optimizer = torch.optim.Adam(net.parameters(), lr=lr)
    bar = tqdm(range(epochs), desc="fit estimator", unit="epoch", disable=not progress)
    for _ in bar:
        net.train()
        for batch in train[torch.randperm(len(train), generator=generator)].split(batch_size):
            loss = nn.functional.mse_loss(net(inputs[batch]), targets[batch])
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
        net.eval()
        with torch.no_grad():
            val_loss = float(nn.functional.mse_loss(net(inputs[val]), targets[val]))
        bar.set_postfix(train=f"{loss.item():.4f}", validation=f"{val_loss:.4f}")
    with torch.no_grad():
        error = (estimator.from_unit(net(inputs[val])) - estimator.from_unit(targets[val])).abs().mean(0)
    estimator.info = {
        "episodes": int(episodes),
        "epochs": int(epochs),
        "windows": int(len(inputs)),
        "policy": policy_name,
        "seed": int(seed),
        "validation_mae": [float(e) for e in error],
    }
    log.info("estimator: %d windows, held-out MAE %s", len(inputs), estimator.info["validation_mae"])
    return estimator

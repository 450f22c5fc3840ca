"""The contract of a run: :class:`Protocol`, how long to train and how often to evaluate, with its cross-field checks.

:mod:`hyperrl.training.config_schema` builds the protocol's Hydra schema from it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, fields

from hyperrl.common.errors import ConfigError

__all__ = ["Protocol", "BUDGETS"]

BUDGETS = ("episodes", "frames")


@dataclass
class Protocol:
    """How long to train and how often to evaluate (``conf/protocol/*.yaml``)."""

    name: str = "quick"  # the defaults are conf/protocol/quick.yaml's
    total_episodes: int = 200
    warmup_episodes: int = 10
    eval_every: int = 20
    eval_episodes: int = 100
    n_envs: int = 10
    batch_size: int = 128
    updates_per_episode: int = 50
    buffer_size: int = 200_000
    checkpoint_every: int = 1
    max_steps: int | None = None  # shorter episodes than the env's default (smoke tests)
    # What total_episodes, eval_every and updates_per_episode count: finished episodes, or (frames) the frames of
    # full-length episodes, for envs whose episodes end early (Hopper's falls) and would end a run in its warm-up.
    budget: str = "episodes"

    @property
    def warmup_iterations(self) -> int:
        """Collections of ``n_envs`` random-action episodes: the warm-up rounded up to whole collections."""
        return math.ceil(self.warmup_episodes / self.n_envs)

    def episode_steps(self, env_max_steps: int) -> int:
        """The episode length of a run under this protocol: its ``max_steps`` where set, else the env's.

        Example:
            >>> Protocol().episode_steps(800), Protocol(max_steps=12).episode_steps(800)
            (800, 12)
        """
        return int(self.max_steps if self.max_steps is not None else env_max_steps)

    def spent(self, episodes: int, frames: int, episode_steps: int) -> int:
        """The budget a run has used: its finished ``episodes``, or under ``budget: frames`` its frames in episodes.

        Example:
            >>> Protocol().spent(37, 4000, 200), Protocol(budget="frames").spent(37, 4000, 200)
            (37, 20)
        """
        return episodes if self.budget == "episodes" else frames // episode_steps

    def planned_updates(self) -> int:
        """Gradient updates of a run whose episodes all last the full length (goals reached early change it)."""
        iterations = math.ceil(self.total_episodes / self.n_envs)
        return self.updates_per_episode * self.n_envs * max(0, iterations - self.warmup_iterations)

    def validate(self, episode_steps: int | None = None, policy_delay: int | None = None) -> None:
        """Reject a protocol under which a run would crash, or silently not learn or not evaluate.

        ``episode_steps`` (the env's episode length under this protocol, ``max_steps`` included) and the
        agent's ``policy_delay`` enable the checks that need them; :func:`train` passes both before any work.
        (An ``eval_every`` beyond ``total_episodes`` is fine: the last iteration always evaluates.)

        Example:
            >>> Protocol(name="smoke", total_episodes=6, warmup_episodes=2, n_envs=2, batch_size=16).validate(12, 2)
            >>> try:
            ...     Protocol(batch_size=500, buffer_size=100).validate()
            ... except ConfigError as err:
            ...     print(err)
            protocol.batch_size=500 exceeds protocol.buffer_size=100: the replay buffer can never hold a batch, \
so no gradient update would run
        """
        for f in fields(self):
            value, wanted = getattr(self, f.name), (str if f.name in ("name", "budget") else int)
            if (value is None and f.name == "max_steps") or (isinstance(value, wanted) and not isinstance(value, bool)):
                continue
            kind = "a string" if wanted is str else "an integer" + (" or null" if f.name == "max_steps" else "")
            raise ConfigError(f"protocol.{f.name} must be {kind}, got {value!r} ({type(value).__name__})")
        positive = (
            "total_episodes",
            "eval_every",
            "eval_episodes",
            "n_envs",
            "batch_size",
            "buffer_size",
            "checkpoint_every",
        )
        for key in positive:
            if int(getattr(self, key)) < 1:
                raise ConfigError(f"protocol.{key} must be >= 1, got {getattr(self, key)}")
        if self.budget not in BUDGETS:
            raise ConfigError(f"protocol.budget must be one of {', '.join(BUDGETS)}, got {self.budget!r}")
        if self.warmup_episodes < 0:
            raise ConfigError(f"protocol.warmup_episodes must be >= 0, got {self.warmup_episodes}")
        if self.updates_per_episode < 1:
            raise ConfigError(
                f"protocol.updates_per_episode must be >= 1, got {self.updates_per_episode}: "
                "without gradient updates the run would not learn"
            )
        if self.max_steps is not None and self.max_steps < 1:
            raise ConfigError(f"protocol.max_steps must be >= 1 or null, got {self.max_steps}")
        if self.batch_size > self.buffer_size:
            raise ConfigError(
                f"protocol.batch_size={self.batch_size} exceeds protocol.buffer_size={self.buffer_size}: "
                "the replay buffer can never hold a batch, so no gradient update would run"
            )
        warmup = self.warmup_iterations * self.n_envs
        if warmup >= self.total_episodes:
            raise ConfigError(
                f"protocol.warmup_episodes={self.warmup_episodes} is collected as {self.warmup_iterations} "
                f"collection(s) of n_envs={self.n_envs} episodes, {warmup} episodes, which reaches "
                f"total_episodes={self.total_episodes}: the run would end before its first update"
            )
        if episode_steps is not None:
            # Updates start with the first collection after the warm-up, once the buffer holds a batch.
            first = (self.warmup_iterations + 1) * self.n_envs * episode_steps
            if first < self.batch_size:
                whole_run = math.ceil(self.total_episodes / self.n_envs) * self.n_envs * episode_steps
                consequence = (
                    f"the whole run collects at most {whole_run}, so it would make no gradient update"
                    if whole_run < self.batch_size
                    else "the first training collections would make no gradient update"
                )
                raise ConfigError(
                    f"protocol.batch_size={self.batch_size} needs more transitions than the warm-up and the first "
                    f"training collection gather ({self.warmup_iterations + 1} collections x n_envs={self.n_envs} "
                    f"x {episode_steps} steps = {first}): {consequence}; lower batch_size or raise warmup_episodes"
                )
        if policy_delay is not None and policy_delay > self.planned_updates():
            raise ConfigError(
                f"agent.policy_delay={policy_delay} exceeds the {self.planned_updates()} gradient updates of this "
                "protocol: the actor would never be updated"
            )

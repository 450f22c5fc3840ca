"""The data side of training: the ``Collector`` that rolls out the batched env, and the replay buffer it fills.

:func:`make_collector` builds the TorchRL ``Collector`` of :func:`hyperrl.training.train.train` (and of
``benchmarks/collect.py``), :func:`reset_if_mid_episode` keeps its collections to whole episodes, and
:func:`make_replay_buffer` holds the transitions, with the :data:`BUFFER_KEYS` that the updates read.
"""

from __future__ import annotations

from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModuleBase
from torchrl.collectors import Collector
from torchrl.data import LazyTensorStorage, TensorDictReplayBuffer
from torchrl.envs import EnvBase

__all__ = ["BUFFER_KEYS", "make_collector", "make_replay_buffer", "reset_if_mid_episode"]

# Keys a transition needs for the TD3 and SAC losses; the rest (costs, init flags) is logged, not stored.
BUFFER_KEYS = (
    "observation",
    "params",
    "action",
    ("next", "observation"),
    ("next", "params"),
    ("next", "reward"),
    ("next", "done"),
    ("next", "terminated"),
)


def make_collector(
    env: EnvBase,
    policy: TensorDictModuleBase | None,
    frames_per_batch: int,
    init_random_frames: int | None = None,
    reset_at_each_iter: bool = True,
    **collector_options: Any,
) -> Collector:
    """The training ``Collector``: ``frames_per_batch`` frames per iteration.

    ``reset_at_each_iter=True`` resets every env at the start of each iteration, as TorchRL's option
    does. With ``False`` an iteration continues from the collector's own reset of the envs that ended
    at the previous iteration's last frame; the trainer resets the iterations that would start with an
    env mid-episode (:func:`reset_if_mid_episode`), so both modes collect whole, independent episodes, and
    ``False`` saves a KS burn-in per iteration (``benchmarks/collect.py``). ``collector_options`` go to
    the ``Collector`` as they are (``benchmarks/collect.py``: ``compile_policy``).

    The env goes in bare. TorchRL asks for an ``InitTracker`` by default (and would append one from
    v0.16), for recurrent policies and noise processes that restart with each episode; these
    feed-forward policies read no ``is_init``, and the ``TransformedEnv`` costs a tenth of a KS step at
    ``n_envs = 1`` (``benchmarks/collect.py``). Nor does it track trajectory ids: episodes are cut by
    their ``done`` flags, and the replay buffer samples transitions uniformly.

    Example:
        >>> from hyperrl.agents import build_agent
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[2], seed=0, max_steps=5)
        >>> agent = build_agent("td3", env, {"hidden": [8, 8]})
        >>> collector = make_collector(env, agent.exploration_policy, 10, reset_at_each_iter=False)
        >>> batch = next(iter(collector))
        >>> batch.shape, reset_if_mid_episode(collector, batch)  # both episodes ended at the last frame
        (torch.Size([2, 5]), False)
        >>> collector.shutdown()
    """
    return Collector(
        env,
        policy,
        frames_per_batch=frames_per_batch,
        total_frames=-1,
        init_random_frames=init_random_frames,
        reset_at_each_iter=reset_at_each_iter,
        device=env.device,
        storing_device=env.device,
        auto_register_policy_transforms=False,
        track_traj_ids=False,
        **collector_options,
    )


def reset_if_mid_episode(collector: Collector, batch: TensorDictBase) -> bool:
    """Reset ``collector`` if an env of ``batch`` (``(n_envs, frames)``) was mid-episode at its last frame.

    For ``reset_at_each_iter=False``: then the next iteration starts with every env at a fresh episode,
    as with ``True``. Returns whether it reset.
    """
    if bool(batch["next", "done"][..., -1, :].all()):
        return False
    collector.reset()
    return True


def make_replay_buffer(size: int, batch_size: int, device: torch.device) -> TensorDictReplayBuffer:
    """A uniform replay buffer of ``size`` transitions on ``device``, sampling ``batch_size`` of them at a time.

    Example:
        >>> from tensordict import TensorDict
        >>> buffer = make_replay_buffer(100, 4, torch.device("cpu"))
        >>> _ = buffer.extend(TensorDict({"observation": torch.zeros(10, 3)}, batch_size=[10]))  # its indices
        >>> len(buffer), buffer.sample().shape
        (10, torch.Size([4]))
    """
    return TensorDictReplayBuffer(storage=LazyTensorStorage(size, device=device), batch_size=batch_size)

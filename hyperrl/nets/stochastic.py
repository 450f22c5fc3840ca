"""SAC's stochastic policy and the deterministic policy that evaluates and deploys it.

SAC (Haarnoja et al. 2018) trains and explores with a squashed Gaussian, ``a = tanh(u)``,
``u ~ N(loc, scale)``: :func:`tanh_normal_actor` wraps a network that writes ``loc`` and ``scale`` into
TorchRL's ``ProbabilisticActor`` with a ``TanhNormal`` distribution. It samples under
``ExplorationType.RANDOM`` (the collector's default, and what ``SACLoss`` sets for its own calls) and
acts by the distribution's deterministic sample, ``tanh(loc)``, under ``ExplorationType.DETERMINISTIC``.

:class:`DeterministicPolicy` pins the second behaviour, whatever exploration type is set around it. It
is a SAC agent's ``agent.actor``: the module that the trainer evaluates and writes to ``actor.pt``, and
that :func:`hyperrl.load_policy` returns, so a loaded policy acts exactly as in the run's evaluations.
"""

from __future__ import annotations

from typing import Any

from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule, TensorDictSequential
from torchrl.envs import ExplorationType, set_exploration_type
from torchrl.modules import ProbabilisticActor, TanhNormal

__all__ = ["tanh_normal_actor", "DeterministicPolicy"]


def tanh_normal_actor(gaussian: TensorDictModule) -> ProbabilisticActor:
    """The SAC policy ``action ~ TanhNormal(loc, scale)`` on actions in ``[-1, 1]``.

    ``gaussian`` reads the context (``observation``, ``params``) and writes ``loc`` and ``scale``
    (:func:`hyperrl.nets.hyper_gaussian_actor` or :func:`hyperrl.nets.mlp_gaussian_actor`). Every env of
    the package has actions in ``[-1, 1]``, the ``TanhNormal`` default range.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> from hyperrl.nets import mlp_gaussian_actor, tanh_normal_actor
        >>> policy = tanh_normal_actor(mlp_gaussian_actor(["observation", "params"], 7, 2, (16, 16)))
        >>> td = TensorDict({"observation": torch.rand(5, 3), "params": torch.rand(5, 4)}, [5])
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     action = policy(td)["action"]
        >>> action.shape, bool(action.abs().max() <= 1)
        (torch.Size([5, 2]), True)
    """
    return ProbabilisticActor(
        gaussian,
        in_keys=["loc", "scale"],
        out_keys=["action"],
        distribution_class=TanhNormal,
        return_log_prob=False,
    )


class DeterministicPolicy(TensorDictSequential):
    """A stochastic actor that always acts by its deterministic sample (``TanhNormal``: ``tanh(loc)``).

    It sets ``ExplorationType.DETERMINISTIC`` around ``stochastic_actor``, so it acts the same inside a
    collector (which sets ``RANDOM``) as in an evaluation. It shares ``stochastic_actor``'s parameters:
    training the one trains the other. Reads what ``stochastic_actor`` reads (``observation``, ``params``)
    and writes ``loc``, ``scale`` and ``action``.

    Example:
        >>> import torch
        >>> from tensordict import TensorDict
        >>> from torchrl.envs import ExplorationType, set_exploration_type
        >>> from hyperrl.nets import DeterministicPolicy, mlp_gaussian_actor, tanh_normal_actor
        >>> policy = DeterministicPolicy(tanh_normal_actor(mlp_gaussian_actor(["observation"], 3, 2, (16,))))
        >>> td = TensorDict({"observation": torch.rand(5, 3)}, [5])
        >>> with set_exploration_type(ExplorationType.RANDOM):
        ...     out = policy(td)
        >>> torch.equal(out["action"], torch.tanh(out["loc"]))
        True
    """

    def __init__(self, stochastic_actor: ProbabilisticActor) -> None:
        super().__init__(stochastic_actor)

    @property
    def stochastic_actor(self) -> ProbabilisticActor:
        """The wrapped policy: what SAC trains and explores with."""
        return self.module[0]

    def forward(self, tensordict: TensorDictBase, *args: Any, **kwargs: Any) -> TensorDictBase:
        with set_exploration_type(ExplorationType.DETERMINISTIC):
            return super().forward(tensordict, *args, **kwargs)

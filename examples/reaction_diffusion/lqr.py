"""The exact optimum of :class:`~reaction_diffusion.ReactionDiffusionEnv` in every mu: finite-horizon discrete LQR.

The env *is* the discrete linear system ``y_{k+1} = A_d(mu) y_k + B_d a_k`` (zero-order hold, exact), and its
reward is ``-(y_k' Q y_k + a_k' R a_k)`` with ``Q = h I`` (``h sum_j y_j^2``, the grid's ``int y^2 dx``) and
``R = alpha I``, summed over ``k = 0 .. T-1``: the state cost of a step is taken on the state *before* the
action, so the final state ``y_T`` is not costed (no terminal weight). The integral cost is thus discretised
exactly as the env rewards it (a sampled stage cost, not the continuous-time integral over each hold
interval), so the LQR below minimises precisely the negated return the agents maximise, and

- :func:`riccati` runs the backward recursion ``P_T = 0``,
  ``K_k = (R + B' P_{k+1} B)^{-1} B' P_{k+1} A``, ``P_k = Q + A' P_{k+1} (A - B K_k)``, batched over mu;
- the unconstrained optimum of an episode from ``y_0`` is ``y_0' P_0 y_0`` (:func:`optimal_cost`), a bound
  on every policy's return (``return <= -y_0' P_0 y_0``), reached by ``a_k = -K_k y_k``;
- :class:`LQRPolicy` is that feedback clipped to the env's action bounds ``[-1, 1]``, as a TensorDict
  policy reading ``observation`` (the state and the elapsed fraction ``k / T``, hence the gain ``K_k``) and
  ``params``. When no action saturates along an episode it *is* the optimum, and its return equals the bound.

``python examples/reaction_diffusion/lqr.py [--episodes N]`` prints the clipped LQR return against the
bound and how often it saturates, in and out of the training range.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule
from torch import nn

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script: import the env beside it

from reaction_diffusion import ReactionDiffusionEnv  # noqa: E402

__all__ = ["riccati", "stationary_gain", "optimal_cost", "LQRFeedback", "LQRPolicy", "lqr_policy", "main"]


def riccati(
    A: torch.Tensor, B: torch.Tensor, Q: torch.Tensor, R: torch.Tensor, horizon: int
) -> tuple[torch.Tensor, torch.Tensor]:
    """Finite-horizon discrete LQR without terminal cost: gains ``K`` ``(*batch, horizon, m, n)`` and ``P_0``.

    ``A`` ``(*batch, n, n)``, ``B`` ``(*batch, n, m)``, ``Q`` ``(n, n)``, ``R`` ``(m, m)``;
    ``a_k = -K[..., k, :, :] y_k`` minimises ``sum_{k<horizon} y_k' Q y_k + a_k' R a_k``
    with optimal value ``y_0' P_0 y_0``.

    Example:
        >>> A, B = torch.tensor([[[1.1]]], dtype=torch.float64), torch.tensor([[[1.0]]], dtype=torch.float64)
        >>> K, P0 = riccati(A, B, torch.eye(1, dtype=torch.float64), torch.eye(1, dtype=torch.float64), 1)
        >>> float(K[0, 0]), float(P0[0])  # one step: nothing to gain from acting on an uncosted next state
        (0.0, 1.0)
    """
    P = torch.zeros_like(A)
    gains = []
    At, Bt = A.mT, B.mT
    for _ in range(horizon):
        BtP = Bt @ P
        K = torch.linalg.solve(R + BtP @ B, BtP @ A)
        P = Q + At @ P @ (A - B @ K)
        P = 0.5 * (P + P.mT)  # keep it symmetric against round-off
        gains.append(K)
    return torch.stack(gains[::-1], dim=-3), P


def stationary_gain(
    A: torch.Tensor, B: torch.Tensor, Q: torch.Tensor, R: torch.Tensor, horizon: int = 2000
) -> tuple[torch.Tensor, torch.Tensor]:
    """The long-horizon limit ``(K_inf, P_inf)`` of :func:`riccati`: the first gain of a ``horizon``-step problem."""
    K, P = riccati(A, B, Q, R, horizon)
    return K[..., 0, :, :], P


def cost_matrices(env: ReactionDiffusionEnv) -> tuple[torch.Tensor, torch.Tensor]:
    """``(Q, R)`` of the env's reward, float64: ``Q = h I``, ``R = alpha I``."""
    eye_n = torch.eye(env.state_dim, dtype=torch.float64, device=env.device)
    eye_m = torch.eye(env.action_dim, dtype=torch.float64, device=env.device)
    return env.state_weight * eye_n, env.alpha * eye_m


def optimal_cost(env: ReactionDiffusionEnv, params: torch.Tensor, state: torch.Tensor) -> torch.Tensor:
    """The unconstrained optimal cost ``y_0' P_0 y_0`` ``(batch,)`` of episodes from ``state`` at ``params``.

    Example:
        >>> env = ReactionDiffusionEnv(batch_size=[3], seed=0)
        >>> td = env.reset()
        >>> optimal_cost(env, td["params"], env.state).shape
        torch.Size([3])
    """
    A, B = env.discrete_model(params)
    _, P0 = riccati(A, B, *cost_matrices(env), env.max_steps)
    y0 = state.to(torch.float64)
    return torch.einsum("bi,bij,bj->b", y0, P0, y0)


class LQRFeedback(nn.Module):
    """``a = clip(-K_k(mu) y, -1, 1)`` from ``(observation, params)``; the gains per distinct mu, cached.

    Counts, per row of the batch, the steps at which the unclipped action left ``[-1, 1]`` (``saturated``)
    since the last :meth:`reset_counts`.
    """

    def __init__(self, env: ReactionDiffusionEnv) -> None:
        super().__init__()
        self.env = env
        self.Q, self.R = cost_matrices(env)
        self._mu: torch.Tensor | None = None
        self._gains: torch.Tensor | None = None
        self._index: torch.Tensor | None = None
        self.saturated: torch.Tensor | None = None

    def reset_counts(self) -> None:
        self.saturated = None

    def _gains_for(self, params: torch.Tensor) -> torch.Tensor:
        flat = params.reshape(-1, params.shape[-1]).double()
        if self._mu is None or self._mu.shape != flat.shape or not torch.equal(self._mu, flat):
            unique, index = torch.unique(flat, dim=0, return_inverse=True)
            A, B = self.env.discrete_model(unique)
            self._gains, _ = riccati(A, B, self.Q, self.R, self.env.max_steps)
            self._mu, self._index = flat, index
        return self._gains[self._index]  # (rows, T, m, n)

    def forward(self, observation: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        n, horizon = self.env.state_dim, self.env.max_steps
        y = observation[..., :n].reshape(-1, n).double()
        k = torch.round(observation[..., n].reshape(-1).double() * horizon).long().clamp(0, horizon - 1)
        gains = self._gains_for(params)
        K = gains[torch.arange(y.shape[0], device=y.device), k]
        action = -(K @ y[:, :, None]).squeeze(-1)
        over = (action.abs() > 1.0).any(-1).long()
        self.saturated = over if self.saturated is None or self.saturated.shape != over.shape else self.saturated + over
        return action.clamp(-1.0, 1.0).to(observation.dtype).reshape(*observation.shape[:-1], -1)


def lqr_policy(env: ReactionDiffusionEnv) -> TensorDictModule:
    """The clipped finite-horizon LQR of ``env``'s system as a TensorDict policy (``module`` is the feedback).

    Example:
        >>> env = ReactionDiffusionEnv(batch_size=[2], seed=0)
        >>> env.rollout(env.max_steps, lqr_policy(env))["next", "reward"].shape
        torch.Size([2, 50, 1])
    """
    return TensorDictModule(LQRFeedback(env), in_keys=["observation", "params"], out_keys=["action"])


LQRPolicy = lqr_policy


def saturation_report(env_cfg: Mapping[str, Any], episodes: int, seed: int) -> dict[str, float]:
    """Clipped LQR against the bound on ``episodes`` episodes drawn as in training (``env_cfg``'s ranges)."""
    from hyperrl.envs import make_env
    from hyperrl.envs.rollouts import rollout_from, rollout_returns

    env = make_env(env_cfg, batch_size=episodes, seed=seed)
    start = env.reset()
    bound = -optimal_cost(env, start["params"], env.state)
    policy = lqr_policy(env)
    result = rollout_returns(rollout_from(env, policy, start.select("params").set("state", env.state)))
    saturated = policy.module.saturated
    returns = result["return"].double().reshape(-1)
    return {
        "episodes": episodes,
        "lqr_return_mean": float(returns.mean()),
        "bound_mean": float(bound.mean()),
        "episodes_saturating": float((saturated > 0).double().mean()),
        "steps_saturating": float(saturated.sum() / (episodes * env.max_steps)),
        "max_relative_gap_unsaturated": float(
            ((returns - bound).abs() / bound.abs())[saturated == 0].max() if (saturated == 0).any() else float("nan")
        ),
    }


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="examples/reaction_diffusion/lqr.py", description=__doc__.split("\n")[0])
    parser.add_argument("--episodes", type=int, default=1000)
    parser.add_argument("--seed", type=int, default=0)
    args = parser.parse_args(argv)
    base = {"name": "reaction_diffusion", "system": "reaction_diffusion.ReactionDiffusionEnv"}
    lam, c = ReactionDiffusionEnv.map_axes
    cases = {
        "training range": base,
        "map range": {**base, "lam_range": list(lam[1:]), "c_range": list(c[1:])},
    }
    for label, cfg in cases.items():
        report = saturation_report(cfg, args.episodes, args.seed)
        print(f"{label}: " + ", ".join(f"{k} {v:.6g}" for k, v in report.items()))
    return 0


if __name__ == "__main__":
    sys.exit(main())

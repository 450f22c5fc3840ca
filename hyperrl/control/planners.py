"""Trajectory optimisers over a planning model: batched Adam through autograd, and the cross-entropy method.

Both see the system only through its pure transition (:func:`~hyperrl.control.models.horizon_return` steps
``model.transition``, the env's own :meth:`~hyperrl.envs.ParametricEnv.transition`), so they plan for any
system that has one.

Every function here plans for a batch of ``B`` independent instances at once: the objective is the sum
of their returns, so each instance's actions get exactly the gradient of its own return, and Adam's
per-coordinate updates keep the instances independent. Plans live in action space ``[-1, 1]``;
gradient steps work on ``u`` with ``a = tanh(u)``, which keeps the bounds without projection.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import torch
from tqdm.auto import tqdm

from hyperrl.control.models import PlanningModel, horizon_return

__all__ = ["PlannerSettings", "gradient_plan", "cem_plan", "pursuit_plan", "plan"]

logger = logging.getLogger(__name__)

# atanh of a saturated action is infinite: plans are pulled this far inside the box before they are
# turned into tanh parameters. Adam's step does not depend on the gradient's scale, so a coordinate at
# 1 - 1e-3 (tanh' = 2e-3) still moves off the bound as fast as any other when its gradient says so.
_EDGE = 1.0 - 1e-3


@dataclass(frozen=True)
class PlannerSettings:
    """How :func:`plan` optimises the next ``horizon`` actions at each re-planning step.

    ``candidates > 0``: ``iterations`` rounds of the cross-entropy method with ``candidates`` plans per
    instance (the ``elites`` best refit a Gaussian around the plan; its noise is piecewise linear between
    knots ``knot_spacing`` steps apart, so sampled plans are smooth), then ``gradient_steps`` Adam steps on
    the ``refine`` best plans (the ``refine`` best plans of a round are also carried into the next one).
    ``candidates == 0``: ``iterations`` Adam steps on the warm-started plan. ``explore`` is the share of the
    samples drawn with the initial spread ``init_std`` instead of the refit one (restarts).
    ``terminal_weight`` scales the model's cost-to-go estimate at the horizon's end; ``soft_termination``
    is the temperature of the smooth goal surrogate used by the gradient steps (``None``: exact).
    """

    horizon: int
    iterations: int
    replan_every: int = 1
    candidates: int = 0
    elites: int = 16
    knot_spacing: int = 10
    init_std: float = 0.5
    min_std: float = 0.05
    gradient_steps: int = 0
    refine: int = 1
    lr: float = 0.1
    terminal_weight: float = 0.0
    soft_termination: float | None = None
    pursuit: bool = False
    explore: float = 0.0
    gradient_window: int | None = None

    def validate(self) -> None:
        for name in ("horizon", "iterations", "replan_every"):
            if not (isinstance(getattr(self, name), int) and getattr(self, name) >= 1):
                raise ValueError(f"mpc: {name} must be an integer >= 1, got {getattr(self, name)!r}")
        if self.replan_every > self.horizon:
            raise ValueError(f"mpc: replan_every={self.replan_every} exceeds horizon={self.horizon}")
        if self.candidates < 0 or self.gradient_steps < 0:
            raise ValueError("mpc: candidates and gradient_steps must be >= 0")
        if self.candidates and not (1 <= self.elites <= self.candidates):
            raise ValueError(f"mpc: elites must be in [1, candidates={self.candidates}], got {self.elites}")
        if self.refine < 1 or (self.candidates and self.gradient_steps and self.refine > self.elites):
            raise ValueError(f"mpc: refine must be in [1, elites={self.elites}], got {self.refine}")
        if self.gradient_window is not None and self.gradient_window < 1:
            raise ValueError(f"mpc: gradient_window must be >= 1 or None, got {self.gradient_window}")
        if not 0 <= self.explore <= 1:
            raise ValueError(f"mpc: explore must be a fraction in [0, 1], got {self.explore}")
        if not (self.knot_spacing >= 1 and self.init_std > 0 and self.min_std >= 0 and self.lr > 0):
            raise ValueError("mpc: knot_spacing >= 1, init_std > 0, min_std >= 0 and lr > 0 are required")
        if self.soft_termination is not None and not self.soft_termination > 0:
            raise ValueError(
                f"mpc: soft_termination must be a positive temperature or None, got {self.soft_termination}"
            )

    def model_steps_per_replan(self) -> int:
        """Planning-model steps per instance and re-planning (a backward pass counted as two forwards)."""
        if not self.candidates:
            return 3 * self.iterations * self.horizon
        polish = (3 * self.gradient_steps + 1) * self.refine if self.gradient_steps else 0
        return self.horizon * (self.iterations * self.candidates + polish)


def gradient_plan(
    model: PlanningModel,
    state: torch.Tensor,
    k0: int,
    plans: torch.Tensor,
    params: torch.Tensor,
    *,
    steps: int,
    lr: float,
    terminal_weight: float = 0.0,
    soft_termination: float | None = None,
    gradient_window: int | None = None,
    decay: bool = True,
    progress: bool = False,
) -> tuple[torch.Tensor, torch.Tensor]:
    """``steps`` Adam steps on the tanh parameters of ``plans`` ``(B, n, H, d)``; the best plans seen.

    ``state`` ``(B, ...)`` and ``params`` ``(B, P)`` are one instance per row; the ``n`` plans of a row are
    refined independently. Returns ``(best plans (B, n, H, d), their exact returns (B, n))``: the best
    iterate of each plan by the exact return, so a step that overshoots is never kept. Non-finite
    gradients (a KS trajectory that blows up) are zeroed so one bad plan cannot poison Adam's moments.
    ``decay`` anneals the learning rate to 5% by a cosine schedule; ``progress`` shows a progress bar.

    Example:
        >>> import torch
        >>> from hyperrl.envs import GyreEnv
        >>> from hyperrl.control.models import planning_model
        >>> env = GyreEnv(batch_size=[2], seed=0)
        >>> td = env.reset()
        >>> plans, returns = gradient_plan(planning_model(env), env.state, 0, torch.zeros(2, 1, 20, 2),
        ...                                td["params"], steps=5, lr=0.1)
        >>> plans.shape, returns.shape
        (torch.Size([2, 1, 20, 2]), torch.Size([2, 1]))
    """
    state_b = state.unsqueeze(1)
    params_b = params.unsqueeze(1)
    exact = soft_termination is None
    u = torch.atanh(plans.detach().clamp(-_EDGE, _EDGE)).requires_grad_(True)
    optimiser = torch.optim.Adam([u], lr=lr)
    schedule = torch.optim.lr_scheduler.CosineAnnealingLR(optimiser, T_max=max(steps, 1), eta_min=0.05 * lr)
    best_plans = plans.detach().clone()
    best_returns = torch.full(plans.shape[:2], -torch.inf, dtype=plans.dtype, device=plans.device)

    def keep_best(candidate: torch.Tensor, returns: torch.Tensor) -> None:
        better = torch.isfinite(returns) & (returns > best_returns)
        best_returns.copy_(torch.where(better, returns, best_returns))
        best_plans.copy_(torch.where(better[..., None, None], candidate, best_plans))

    for _ in tqdm(range(steps), desc="open loop", disable=not progress, leave=False):
        actions = torch.tanh(u)
        with torch.enable_grad():
            returns = horizon_return(
                model,
                state_b,
                k0,
                actions,
                params_b,
                terminal_weight=terminal_weight,
                soft_termination=soft_termination,
                gradient_window=gradient_window,
            )
        if exact:
            keep_best(actions.detach(), returns.detach())
        else:
            with torch.no_grad():
                keep_best(
                    actions.detach(),
                    horizon_return(model, state_b, k0, actions, params_b, terminal_weight=terminal_weight),
                )
        optimiser.zero_grad(set_to_none=True)
        # Rows whose return is not finite contribute nothing (their gradient would be NaN).
        objective = torch.where(torch.isfinite(returns), returns, torch.zeros_like(returns)).sum()
        (-objective).backward()
        u.grad = torch.where(torch.isfinite(u.grad), u.grad, torch.zeros_like(u.grad))
        optimiser.step()
        if decay:
            schedule.step()
    with torch.no_grad():
        actions = torch.tanh(u)
        keep_best(actions, horizon_return(model, state_b, k0, actions, params_b, terminal_weight=terminal_weight))
    return best_plans, best_returns


def pursuit_plan(
    model: PlanningModel, state: torch.Tensor, k0: int, horizon: int, params: torch.Tensor
) -> torch.Tensor:
    """Gyre only: the plan of "head for the target at full speed" simulated in the model, ``(B, H, 2)``.

    A feedback law turned into an open-loop candidate: it ignores the flow, but it gives the sampler a
    sensible plan to start from and to compare against at every re-planning step.
    """
    actions = []
    for j in range(horizon):
        direction = params[..., :2] - state
        # Full speed when farther than 0.2 per axis, proportional inside: no chattering at the target.
        action = torch.clamp(5.0 * direction, -1.0, 1.0)
        actions.append(action)
        state = model.transition(state, k0 + j, action, params).next_state
    return torch.stack(actions, dim=-2)


def _knot_weights(horizon: int, spacing: int, dtype: torch.dtype, device: torch.device) -> torch.Tensor:
    """``(H, K)`` linear-interpolation weights from knots every ``spacing`` steps to the ``H`` steps."""
    n_knots = (horizon - 1) // spacing + 2
    position = torch.arange(horizon, dtype=dtype, device=device) / spacing
    knots = torch.arange(n_knots, dtype=dtype, device=device)
    return torch.clamp(1.0 - torch.abs(position[:, None] - knots[None, :]), min=0.0)


def cem_plan(
    model: PlanningModel,
    state: torch.Tensor,
    k0: int,
    warm: torch.Tensor,
    params: torch.Tensor,
    settings: PlannerSettings,
    generator: torch.Generator,
    extra: torch.Tensor | None = None,
) -> tuple[torch.Tensor, torch.Tensor]:
    """The cross-entropy method around the warm start ``warm`` ``(B, H, d)``; ``(elites, returns)`` sorted.

    Each round evaluates ``settings.candidates`` plans per instance with the exact return of the model:
    the best plans so far (carried over, so the best is never lost), the Gaussian's mean, and samples of
    smooth noise around it, clipped to the bounds. ``extra`` ``(B, m, H, d)`` are further fixed candidates
    of the first round (for example :func:`pursuit_plan`). Returns the final elites ``(B, elites, H, d)``
    with their returns ``(B, elites)``, best first.
    """
    B, H, d = warm.shape
    weights = _knot_weights(H, settings.knot_spacing, warm.dtype, warm.device)  # (H, K)
    n_knots = weights.shape[1]
    mean = warm
    std = torch.full((B, n_knots, d), settings.init_std, dtype=warm.dtype, device=warm.device)
    wide = std[:, None]
    carry = warm[:, None] if extra is None else torch.cat((warm[:, None], extra), dim=1)
    state_b, params_b = state.unsqueeze(1), params.unsqueeze(1)
    elites = returns = None
    for _ in range(settings.iterations):
        n_samples = max(settings.candidates - carry.shape[1] - 1, 0)
        noise = torch.randn(B, n_samples, n_knots, d, generator=generator, dtype=warm.dtype, device=warm.device)
        # A share ``explore`` of the samples keeps the initial spread: restarts that can still find another
        # route after the refit has narrowed the search around the current one.
        n_wide = round(settings.explore * n_samples)
        spread = torch.cat((std[:, None].expand(-1, n_samples - n_wide, -1, -1), wide.expand(-1, n_wide, -1, -1)), 1)
        noise = torch.einsum("hk,bskd->bshd", weights, noise * spread)
        samples = torch.clamp(mean[:, None] + noise, -1.0, 1.0)
        candidates = torch.cat((carry, mean[:, None], samples), dim=1)
        with torch.no_grad():
            value = horizon_return(model, state_b, k0, candidates, params_b, terminal_weight=settings.terminal_weight)
        value = torch.where(torch.isfinite(value), value, torch.full_like(value, -torch.inf))
        returns, index = torch.topk(value, settings.elites, dim=1)
        elites = torch.gather(candidates, 1, index[..., None, None].expand(-1, -1, H, d))
        mean = elites.mean(dim=1)
        # The refit spread, read off at the knots, with a floor so the search never collapses to a point.
        knot_steps = torch.clamp(torch.arange(n_knots, device=warm.device) * settings.knot_spacing, max=H - 1)
        std = torch.clamp(elites.std(dim=1)[:, knot_steps], min=settings.min_std)
        carry = elites[:, : min(settings.refine, settings.elites)]
    return elites, returns


def plan(
    model: PlanningModel,
    state: torch.Tensor,
    k0: int,
    warm: torch.Tensor,
    params: torch.Tensor,
    settings: PlannerSettings,
    generator: torch.Generator,
) -> torch.Tensor:
    """One re-planning: the best next ``horizon`` actions ``(B, H, d)`` from ``state`` at step ``k0``.

    Sampling first (when ``settings.candidates``), then, with ``gradient_steps > 0``, gradient refinement
    of the best plans; the plan returned is the best of everything evaluated, by the exact return of the model.
    """
    if not settings.candidates:
        plans, _ = gradient_plan(
            model,
            state,
            k0,
            warm[:, None],
            params,
            steps=settings.iterations,
            lr=settings.lr,
            terminal_weight=settings.terminal_weight,
            soft_termination=settings.soft_termination,
            gradient_window=settings.gradient_window,
        )
        return plans[:, 0]
    extra = pursuit_plan(model, state, k0, warm.shape[1], params)[:, None] if settings.pursuit else None
    elites, returns = cem_plan(model, state, k0, warm, params, settings, generator, extra)
    if settings.gradient_steps:
        refined, refined_returns = gradient_plan(
            model,
            state,
            k0,
            elites[:, : settings.refine],
            params,
            steps=settings.gradient_steps,
            lr=settings.lr,
            terminal_weight=settings.terminal_weight,
            soft_termination=settings.soft_termination,
            gradient_window=settings.gradient_window,
        )
        elites = torch.cat((refined, elites), dim=1)
        returns = torch.cat((refined_returns, returns), dim=1)
    best = torch.argmax(returns, dim=1)
    return elites[torch.arange(elites.shape[0], device=elites.device), best]

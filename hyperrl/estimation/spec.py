"""``true|nominal|noisy:SIGMA|sysid|learned:PATH``: the source of what the policy sees as mu, as text."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from torchrl.envs import Transform

from hyperrl.envs.factory import resolve_system, system_label
from hyperrl.estimation.learned import LearnedEstimator
from hyperrl.estimation.sources import EstimatedParams, NoisyParams, NominalParams
from hyperrl.estimation.sysid import SystemIdentification

__all__ = ["SOURCE_KINDS", "ParamsSpec", "parse_params_source", "make_params_transform"]

SOURCE_KINDS = ("true", "nominal", "noisy", "sysid", "learned")


@dataclass(frozen=True)
class ParamsSpec:
    """A parsed source: ``kind``, and ``sigma`` (noisy) or ``path`` (learned, with its loaded estimator)."""

    kind: str
    sigma: float | None = None
    path: str | None = None
    estimator: LearnedEstimator | None = field(default=None, compare=False, repr=False)

    @property
    def label(self) -> str:
        """The text form, as the CSV files' ``params_source`` column writes it."""
        if self.kind == "noisy":
            return f"noisy:{self.sigma:g}"
        if self.kind == "learned":
            return f"learned:{self.path}"
        return self.kind

    def check_env(self, env_cfg: Mapping[str, Any]) -> None:
        """A learned estimator must be of the env's system; sysid needs the system's identification problem.

        Raises ``ValueError`` otherwise.
        """
        if self.kind == "sysid":
            cls = resolve_system(env_cfg.get("system"))
            if cls.identification_problem is None:
                raise ValueError(f"{system_label(cls)} has no identification problem: sysid cannot estimate its mu")
        if self.estimator is not None and self.estimator.env_cfg.get("system") != env_cfg.get("system"):
            raise ValueError(
                f"the estimator {self.path} is for system {self.estimator.env_cfg.get('system')!r}, "
                f"the runs are of {env_cfg.get('system')!r}"
            )


def parse_params_source(text: str) -> ParamsSpec:
    """Parse ``true``, ``nominal``, ``noisy:SIGMA`` (``SIGMA >= 0``), ``sysid`` or ``learned:PATH``.

    A learned estimator is loaded here, so a missing or unreadable file is reported before any work.
    Raises ``ValueError`` with a one-line message.

    Example:
        >>> parse_params_source("noisy:0.1").sigma, parse_params_source("true").label
        (0.1, 'true')
    """
    kind, _, value = str(text).partition(":")
    if kind not in SOURCE_KINDS:
        raise ValueError(f"unknown params source {text!r}; choose true, nominal, noisy:SIGMA, sysid or learned:PATH")
    if kind == "noisy":
        try:
            sigma = float(value)
        except ValueError:
            raise ValueError(f"noisy:SIGMA needs a number, got {text!r}") from None
        if not (math.isfinite(sigma) and sigma >= 0):
            raise ValueError(f"noisy:SIGMA needs a finite sigma >= 0, got {text!r}")
        return ParamsSpec("noisy", sigma=sigma)
    if kind == "learned":
        if not value:
            raise ValueError("learned:PATH needs the path of an estimator.pt")
        try:
            estimator = LearnedEstimator.load(value)
        except (OSError, ValueError, KeyError, RuntimeError) as err:
            raise ValueError(str(err)) from None
        return ParamsSpec("learned", path=value, estimator=estimator)
    if value:
        raise ValueError(f"the params source {kind!r} takes no value, got {text!r}")
    return ParamsSpec(kind)


def make_params_transform(
    spec: ParamsSpec | str,
    env_cfg: Mapping[str, Any],
    *,
    window: int = 20,
    every: int = 20,
    seed: int = 0,
    starts: bool = True,
    record: bool = False,
    sysid_options: Mapping[str, Any] | None = None,
) -> Transform | None:
    """A fresh transform for ``spec`` on an env of ``env_cfg`` (``None`` for ``true``: the env as it is).

    ``window`` and ``every`` apply to ``sysid`` (a learned estimator reads its own window); ``seed`` is the
    noise generator's. A transform holds per-row state: build one per env.

    Example:
        >>> cfg = {"name": "g", "system": "gyre", "A_range": [0.1, 0.4], "omega_range": [0.6, 3.1]}
        >>> type(make_params_transform("noisy:0.1", cfg)).__name__
        'NoisyParams'
    """
    if isinstance(spec, str):
        spec = parse_params_source(spec)
    spec.check_env(env_cfg)
    if spec.kind == "true":
        return None
    if spec.kind == "nominal":
        return NominalParams(starts=starts)
    if spec.kind == "noisy":
        return NoisyParams(float(spec.sigma), seed=seed, starts=starts)
    if spec.kind == "sysid":
        estimator = SystemIdentification(env_cfg, **dict(sysid_options or {}))
        return EstimatedParams(estimator, window=window, every=every, record=record, starts=starts)
    estimator = spec.estimator if spec.estimator is not None else LearnedEstimator.load(str(spec.path))
    return EstimatedParams(estimator, window=estimator.window, every=every, record=record, starts=starts)

"""Online estimation of the physical parameters mu when they are not known: the two-stage pipeline.

A policy trained with the true mu (stage one) runs on a plant whose physical parameters it does not know;
what it sees instead is a TorchRL transform appended to the env (:mod:`hyperrl.estimation.sources`):
``NominalParams`` (the centre of the training range), ``NoisyParams`` (true plus noise) or ``EstimatedParams``
(an estimator's output from the episode's recent observations and actions; stage two). The estimators share
one interface, ``estimate(td) -> [B, params_dim]``: ``SystemIdentification`` fits mu by gradient through the
differentiable dynamics, ``LearnedEstimator`` is UP-OSI's regression network. ``python -m hyperrl.estimation
fit|robustness|accuracy`` trains an estimator, measures returns under each source and the estimators'
accuracy. Built on dynamics, envs and nets (and on ``hyperrl.common.files`` and ``hyperrl.common.files.load_plain`` for
``estimator.pt``); ``hyperrl.evaluate`` imports it, nothing below does.
"""

from __future__ import annotations

from hyperrl.estimation.base import Estimator, window_tensordict
from hyperrl.estimation.common import DEFAULT_MARGIN, nominal_params, physical_index, training_ranges, widened_config
from hyperrl.estimation.learned import ESTIMATOR_FILE, ESTIMATOR_FORMAT, LearnedEstimator, fit_estimator
from hyperrl.estimation.sources import EstimatedParams, NoisyParams, NominalParams, ParamsSource
from hyperrl.estimation.spec import SOURCE_KINDS, ParamsSpec, make_params_transform, parse_params_source
from hyperrl.estimation.sysid import SystemIdentification

__all__ = [
    "Estimator",
    "window_tensordict",
    "SystemIdentification",
    "LearnedEstimator",
    "fit_estimator",
    "ESTIMATOR_FILE",
    "ESTIMATOR_FORMAT",
    "ParamsSource",
    "NominalParams",
    "NoisyParams",
    "EstimatedParams",
    "ParamsSpec",
    "SOURCE_KINDS",
    "parse_params_source",
    "make_params_transform",
    "physical_index",
    "training_ranges",
    "nominal_params",
    "widened_config",
    "DEFAULT_MARGIN",
]

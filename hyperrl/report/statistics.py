"""Interval estimates with rliable: the interquartile mean and the probability of improvement.

Both draw a 95% stratified-bootstrap percentile interval, seeded per row so a report is the same on every call.
The report asks for them only where every agent involved has at least :data:`MIN_SEEDS` seeds: a bootstrap over
one or two seeds only resamples those seeds, so its interval is no estimate of anything (one seed gives
``[x, x]``, and a probability of improvement of 1.0 with the interval ``[1.0, 1.0]``).
"""

from __future__ import annotations

import math
import warnings
import zlib
from collections.abc import Iterator
from contextlib import contextmanager

import numpy as np

__all__ = [
    "DEFAULT_REPS",
    "DEFAULT_SEED",
    "MIN_SEEDS",
    "iqm",
    "iqm_with_interval",
    "probability_of_improvement",
    "iqm_text",
    "improvement_text",
]

DEFAULT_REPS = 2000

DEFAULT_SEED = 0

# The fewest seeds (finite final returns) per agent for which the report gives an interval or a probability of
# improvement.
MIN_SEEDS = 3


@contextmanager
def _seeded_bootstrap(seed: int, key: str) -> Iterator[np.random.RandomState]:
    """A RandomState for rliable, and numpy's global one seeded alike for the span of the call.

    One stream per row (``key``), so a row's interval depends on the seed and its own runs only. rliable 1.2.0's
    stratified bootstraps draw their indices from ``np.random.choice``, the global state, whatever
    ``random_state`` they are given (measured: two calls with one RandomState gave different intervals); the
    caller's global state is put back afterwards.
    """
    entropy = [seed, zlib.crc32(key.encode())]
    saved = np.random.get_state()
    np.random.seed(entropy)
    try:
        with warnings.catch_warnings():
            # arch deprecates the RandomState that rliable hands it; the stream it draws is the same.
            warnings.simplefilter("ignore", FutureWarning)
            yield np.random.RandomState(entropy)
    finally:
        np.random.set_state(saved)


def iqm(scores: np.ndarray) -> float:
    """Interquartile mean of ``scores`` (rliable's ``aggregate_iqm``), without an interval; NaN scores dropped.

    Example:
        >>> iqm(np.array([-120.0, -100.0]))
        -110.0
    """
    from rliable import metrics

    scores = np.asarray(scores, dtype=float)
    scores = scores[~np.isnan(scores)]
    return float(metrics.aggregate_iqm(scores[:, None])) if scores.size else math.nan


def iqm_with_interval(
    scores: np.ndarray, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED, key: str = ""
) -> tuple[float, float, float]:
    """Interquartile mean of ``scores`` (one per seed) and its 95% stratified-bootstrap interval (rliable).

    Example:
        >>> iqm, low, high = iqm_with_interval(np.array([-120.0, -100.0, -90.0, -300.0, -110.0]), reps=200)
        >>> round(iqm, 2), low <= iqm <= high
        (-110.0, True)
    """
    from rliable import library, metrics

    scores = np.asarray(scores, dtype=float)
    scores = scores[~np.isnan(scores)]
    if not scores.size:
        return math.nan, math.nan, math.nan
    with _seeded_bootstrap(seed, key) as random_state:
        point, interval = library.get_interval_estimates(
            {"scores": scores[:, None]},
            lambda x: np.array([metrics.aggregate_iqm(x)]),
            reps=reps,
            random_state=random_state,
        )
    return float(point["scores"][0]), float(interval["scores"][0, 0]), float(interval["scores"][1, 0])


def probability_of_improvement(
    scores_x: np.ndarray, scores_y: np.ndarray, reps: int = DEFAULT_REPS, seed: int = DEFAULT_SEED, key: str = ""
) -> tuple[float, float, float]:
    """P(X > Y) + P(X = Y) / 2 over the runs of X and Y (rliable), with a 95% stratified-bootstrap interval.

    Example:
        >>> p, low, high = probability_of_improvement(np.array([-1.0, -2.0]), np.array([-3.0, -1.5]), reps=200)
        >>> p, low <= p <= high
        (0.75, True)
    """
    from rliable import library, metrics

    x = np.asarray(scores_x, dtype=float)
    y = np.asarray(scores_y, dtype=float)
    x, y = x[~np.isnan(x)], y[~np.isnan(y)]
    if not (x.size and y.size):
        return math.nan, math.nan, math.nan
    with _seeded_bootstrap(seed, key) as random_state:
        point, interval = library.get_interval_estimates(
            {"pair": [x[:, None], y[:, None]]},
            lambda a, b: np.array([metrics.probability_of_improvement(a, b)]),
            reps=reps,
            random_state=random_state,
        )
    return float(point["pair"][0]), float(interval["pair"][0, 0]), float(interval["pair"][1, 0])


def iqm_text(scores: np.ndarray, spec: str = ".1f", key: str = "") -> str:
    """``IQM [low, high]`` of ``scores`` (one per seed) in the format ``spec``; below :data:`MIN_SEEDS`, their mean.

    Example:
        >>> iqm_text(np.array([-120.0, -100.0]))
        '-110.0 (fewer than 3 seeds)'
        >>> iqm_text(np.array([1200.0, 1500.0, 900.0]), spec=",.0f").split(" [")[0]
        '1,200'
    """
    scores = np.asarray(scores, dtype=float)
    if np.count_nonzero(~np.isnan(scores)) < MIN_SEEDS:
        return f"{np.nanmean(scores):{spec}} (fewer than {MIN_SEEDS} seeds)" if scores.size else "—"
    point, low, high = iqm_with_interval(scores, key=key)
    return f"{point:{spec}} [{low:{spec}}, {high:{spec}}]"


def improvement_text(scores_x: np.ndarray, scores_y: np.ndarray, key: str = "") -> str:
    """``P(X > Y) [low, high]`` to two digits, or ``—`` when X or Y has fewer than :data:`MIN_SEEDS` seeds.

    Example:
        >>> improvement_text(np.array([3.0, 4.0, 5.0]), np.array([1.0, 2.0]))
        '—'
    """
    x, y = np.asarray(scores_x, dtype=float), np.asarray(scores_y, dtype=float)
    if min(np.count_nonzero(~np.isnan(x)), np.count_nonzero(~np.isnan(y))) < MIN_SEEDS:
        return "—"
    point, low, high = probability_of_improvement(x, y, key=key)
    return f"{point:.2f} [{low:.2f}, {high:.2f}]"

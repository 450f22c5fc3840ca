"""Evaluating trained policies: the training-time evaluation, re-evaluation of a run, maps over mu, and figures.

- :mod:`~hyperrl.evaluation.rollouts`: :func:`evaluate`, :func:`episode_sums`, :func:`evaluate_run`, the random
  reference;
- :mod:`~hyperrl.evaluation.maps`: :func:`evaluate_grid`, generalization maps over two parameters;
- :mod:`~hyperrl.evaluation.plots`: the paper's systems figures, controlled rollouts, map figures;
- :mod:`~hyperrl.evaluation.command`: ``python -m hyperrl.evaluate``.
"""

from hyperrl.evaluation.maps import GridAxis, evaluate_grid, grid_values, map_axes, map_episodes_per_cell
from hyperrl.evaluation.rollouts import episode_sums, eval_seed, evaluate, evaluate_run, random_policy_return

__all__ = [
    "GridAxis",
    "episode_sums",
    "eval_seed",
    "evaluate",
    "evaluate_grid",
    "evaluate_run",
    "grid_values",
    "map_axes",
    "map_episodes_per_cell",
    "random_policy_return",
]

"""Turn run folders into the paper's tables (1–4) with interval estimates, and the learning-curve figures.

Reads run folders only (``config.yaml``, ``metrics.csv``, ``summary.json``); of the package it imports only
:mod:`hyperrl.common` (the one error, the command-line conventions, safe files, run-folder names).
For each task (env) and protocol, one row per agent:

- ``train_mean ± train_std``: over seeds, of the mean training-episode return, warm-up episodes excluded;
- ``eval_mean ± eval_std``: over seeds, of the mean over all evaluations of the evaluation return;
- ``final_iqm [final_iqm_low, final_iqm_high]``: the interquartile mean over seeds of the final evaluation return,
  with a 95% stratified-bootstrap interval (rliable);
- ``p_improvement``: the probability that hyperl improves on the agent (Agarwal et al. 2021), on the final
  evaluation returns;
- ``paper_train_mean``, ``paper_eval_mean``: the paper's Tables 1–4 (5 seeds, 2000 training episodes).

Then the questions the paper's single reference cannot answer, as agent-against-agent comparisons
(:data:`COMPARISONS`, written as ``comparisons.csv``): does the hypernetwork help SAC (``hyperl_sac`` against
``sac``), and does SAC help the hypernetwork and the MLP (``hyperl_sac`` against ``hyperl``, ``sac`` against ``td3``).

Runs without ``summary.json`` (unfinished) are left out unless asked for, and counted in the report.

No interval from fewer than 3 seeds (:data:`~hyperrl.report.statistics.MIN_SEEDS`): a bootstrap over one or two
seeds only resamples them, so one seed would give ``[x, x]`` and a probability of improvement of ``1.0 [1.0, 1.0]``.
An agent with fewer than 3 seeds keeps its means, standard deviations and final IQM, but its interval and
``p_improvement`` cells are empty in ``results.csv`` and its ``note`` column reads ``n < 3: no interval``
(``results.md`` writes the mark in those cells, and never sets such a row in bold). A comparison in which x or y
has fewer than 3 seeds is kept in ``comparisons.csv``, with its seeds and final IQMs, empty ``p_improvement`` cells
and the same note: a study still under way shows which comparisons it is to answer, and none is answered yet.

The package's modules, in the order the report uses them: :mod:`~hyperrl.report.runs` (reading and choosing run
folders), :mod:`~hyperrl.report.statistics` (rliable's interval estimates), :mod:`~hyperrl.report.tables` (the
rows, the comparisons, CSV), :mod:`~hyperrl.report.markdown` (``results.md``), :mod:`~hyperrl.report.figures`
(the learning curves) and :mod:`~hyperrl.report.command` (the command line):

    python -m hyperrl.report docs/results/cpu-quick/runs --out docs/results/cpu-quick/report
"""

from __future__ import annotations

from hyperrl.report.command import main
from hyperrl.report.figures import agent_colors, plot_curves
from hyperrl.report.markdown import format_comparisons, format_markdown
from hyperrl.report.runs import AGENT_NOTES, AGENT_ORDER, Run, group_runs, load_runs, select_runs
from hyperrl.report.statistics import (
    DEFAULT_REPS,
    DEFAULT_SEED,
    MIN_SEEDS,
    improvement_text,
    iqm,
    iqm_text,
    iqm_with_interval,
    probability_of_improvement,
)
from hyperrl.report.tables import (
    COLUMNS,
    COMPARISON_COLUMNS,
    COMPARISONS,
    EXTRA_COLUMNS,
    FEW_SEEDS,
    PAPER_EPISODES,
    PAPER_RESULTS,
    comparison_table,
    results_table,
)

# The names of the former single-module report, first those it exported, then its other public ones.
__all__ = [
    "COLUMNS",
    "PAPER_RESULTS",
    "Run",
    "load_runs",
    "select_runs",
    "group_runs",
    "iqm_with_interval",
    "probability_of_improvement",
    "results_table",
    "COMPARISONS",
    "comparison_table",
    "format_markdown",
    "plot_curves",
    "main",
    "AGENT_ORDER",
    "AGENT_NOTES",
    "PAPER_EPISODES",
    "DEFAULT_REPS",
    "DEFAULT_SEED",
    "COMPARISON_COLUMNS",
    "EXTRA_COLUMNS",
    "format_comparisons",
    "agent_colors",
    "MIN_SEEDS",
    "FEW_SEEDS",
    "iqm",
    "iqm_text",
    "improvement_text",
]

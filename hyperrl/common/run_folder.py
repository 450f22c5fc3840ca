"""Run folders: the names of the files a training run writes, how commands find run folders, and how runs are named.

A run folder holds ``config.yaml`` (written first), ``metrics.csv``, ``actor.pt`` (the policy), ``checkpoint.pt``
while it trains and ``summary.json`` once it has finished. Every command that reads runs finds them with
:func:`find_runs`, by one rule: a folder holding a policy, ``actor.pt`` (whose record names its env and agent), or
``checkpoint.pt`` beside the ``config.yaml`` it is rebuilt with.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from hyperrl.common.errors import ConfigError
from hyperrl.common.outputs import input_path

__all__ = [
    "CHECKPOINT_FILE",
    "CONFIG_FILE",
    "METRICS_FILE",
    "POLICY_FILE",
    "REFERENCE_AGENT",
    "RUN_FILES",
    "SUMMARY_FILE",
    "agent_label",
    "find_runs",
    "is_run_folder",
    "run_inputs",
]

log = logging.getLogger(__name__)

CONFIG_FILE = "config.yaml"
METRICS_FILE = "metrics.csv"
POLICY_FILE = "actor.pt"
CHECKPOINT_FILE = "checkpoint.pt"
SUMMARY_FILE = "summary.json"
RUN_FILES = (SUMMARY_FILE, POLICY_FILE, CHECKPOINT_FILE, METRICS_FILE, CONFIG_FILE)  # removal goes in this order

# The agent the tables, maps and figures compare every other agent with: the paper's HypeRL-TD3.
REFERENCE_AGENT = "hyperl"


def is_run_folder(folder: Path) -> bool:
    """Whether ``folder`` holds a run's policy: ``actor.pt``, or ``checkpoint.pt`` beside its ``config.yaml``."""
    checkpoint = (folder / CHECKPOINT_FILE).is_file() and (folder / CONFIG_FILE).is_file()
    return (folder / POLICY_FILE).is_file() or checkpoint


def find_runs(paths: Sequence[str | Path], *, finished_only: bool = False) -> list[Path]:
    """The run folders of ``paths``: each a run folder, its ``actor.pt``, or a folder searched below for run folders.

    Each path must give at least one run; ``finished_only`` keeps the runs with ``summary.json`` (an unfinished
    run's ``actor.pt`` changes at every checkpoint). Finished runs whose policy was not kept (a study may commit
    some seeds' ``actor.pt`` only) are named in a warning. Bad paths raise :class:`ConfigError`.

    Example:
        >>> import tempfile
        >>> root = Path(tempfile.mkdtemp())
        >>> for name in ("seed0", "seed1"):
        ...     (root / name).mkdir()
        ...     for file in (CONFIG_FILE, POLICY_FILE):
        ...         _ = (root / name / file).write_text("")
        >>> [p.name for p in find_runs([root])]
        ['seed0', 'seed1']
    """
    found: list[Path] = []
    for raw in paths:
        path = Path(raw)
        if path.is_file() and path.name == POLICY_FILE:
            path = path.parent
        elif path.is_file():
            # a run is a folder: its config and summary sit beside the policy, which the readers find by its name
            raise ConfigError(
                f"{path} is not a run's {POLICY_FILE}: give its run folder, or put it in one as {POLICY_FILE}"
            )
        if not path.exists():
            raise ConfigError(f"{path} does not exist")
        below = [path] if is_run_folder(path) else _runs_below(path)
        if not below:
            raise ConfigError(f"{path} holds no run: no folder with {POLICY_FILE} (or {CHECKPOINT_FILE}) below it")
        found += below
    runs = list(dict.fromkeys(found))
    if not finished_only:
        return runs
    finished = [run for run in runs if (run / SUMMARY_FILE).is_file()]
    if len(finished) < len(runs):
        log.warning("skipping %d unfinished run(s) (no %s)", len(runs) - len(finished), SUMMARY_FILE)
    if not finished:
        raise ConfigError(f"no finished runs ({POLICY_FILE} with {SUMMARY_FILE}) under {', '.join(map(str, paths))}")
    return finished


def _runs_below(folder: Path) -> list[Path]:
    if not folder.is_dir():
        return []
    marked = sorted({path.parent for name in (POLICY_FILE, CONFIG_FILE) for path in folder.rglob(name)})
    without = [run for run in marked if (run / SUMMARY_FILE).is_file() and not is_run_folder(run)]
    if without:
        names = ", ".join(str(run.relative_to(folder)) for run in without)
        log.warning("skipped %d finished runs without %s: %s", len(without), POLICY_FILE, names)
    return [run for run in marked if is_run_folder(run)]


def run_inputs(paths: Sequence[str | Path], out: str | Path) -> list[str]:
    """The RUN arguments of a command as the inputs of its ``--out`` manifest (:mod:`hyperrl.common.outputs`).

    Each is resolved and made relative to ``out`` (an ``actor.pt`` stands for its folder). A folder of runs
    stays one input: the runs found below it may grow (a study's new seed), and the command regenerates its
    outputs from them.

    Example:
        >>> run_inputs(["/study/runs/td3/seed0/actor.pt", "/study/runs/sac"], "/study/maps")
        ['../runs/td3/seed0', '../runs/sac']
    """
    inputs = []
    for raw in paths:
        path = Path(raw)
        inputs.append(input_path(path.parent if path.name == POLICY_FILE else path, out))
    return inputs


def agent_label(config: Mapping[str, Any]) -> str:
    """How tables and figures name a run's agent: its name, plus what differs from a default run.

    ``hyperl``; ``hyperl_bf16`` (``precision=bf16``); ``hyperl_noisy0.2`` and ``hyperl_learned``
    (two-stage training, ``params_source=noisy:0.2`` or ``learned:PATH``).

    Example:
        >>> agent_label({"agent": {"name": "hyperl"}, "precision": "bf16"})
        'hyperl_bf16'
    """
    label = str(config["agent"]["name"])
    precision = str(config.get("precision", "fp32"))
    if precision != "fp32":
        label += f"_{precision}"
    source = str(config.get("params_source", "true"))
    if source != "true":
        kind, _, value = source.partition(":")
        label += f"_{kind}" + (value if kind == "noisy" else "")
    return label

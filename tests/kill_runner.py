"""``python tests/kill_runner.py <train.py overrides>``: train.py in this process, SIGKILLed at a chosen moment.

The random-kill test (``test_random_kills.py``) drives it through environment variables:

- ``KILL_AT=<phase>:<k>`` sends SIGKILL to this process at the ``k``-th event of ``phase`` in it;
- ``KILL_TRACE=<file>`` appends every event instead, as ``<phase> <checkpoints written so far>``.

Phases: ``env_step`` (a step of the training env: collection), ``eval_step`` (a step of the evaluation
env while an evaluation runs), ``update`` (an optimiser step), ``metrics`` (rows appended to
``metrics.csv``, the checkpoint not yet written), ``policy`` and ``checkpoint`` (in the middle of writing
``actor.pt.tmp`` / ``checkpoint.pt.tmp``: part of the bytes are on disk), ``replace`` (a temporary file
about to be renamed over its target). The hooks wrap library functions from the outside; the library
has no test hook.
"""

from __future__ import annotations

import io
import os
import runpy
import signal
import sys
from pathlib import Path

import torch

import hyperrl.training.persistence as persistence
import hyperrl.training.run as training_run
from hyperrl.common.run_folder import CHECKPOINT_FILE
from hyperrl.envs import GyreEnv, KSEnv

ROOT = Path(__file__).resolve().parents[1]
KILL_AT = os.environ.get("KILL_AT")
TRACE = os.environ.get("KILL_TRACE")
target_phase, _, target_count = (KILL_AT or "::").partition(":")
counts: dict[str, int] = {}
state = {"in_eval": False, "checkpoints": 0}


def event(phase: str) -> bool:
    """Record one event; ``True`` when it is the one to die at (the caller decides how to die)."""
    counts[phase] = counts.get(phase, 0) + 1
    if TRACE:
        with open(TRACE, "a") as fh:
            fh.write(f"{phase} {state['checkpoints']}\n")
    return phase == target_phase and counts[phase] == int(target_count)


def die() -> None:
    sys.stdout.flush()
    sys.stderr.flush()
    os.kill(os.getpid(), signal.SIGKILL)


def wrap_step(cls: type) -> None:
    real = cls._step

    def _step(self, tensordict):
        if event("eval_step" if state["in_eval"] else "env_step"):
            die()
        return real(self, tensordict)

    cls._step = _step


real_evaluate = training_run.evaluate


def evaluate(*args, **kwargs):
    state["in_eval"] = True
    try:
        return real_evaluate(*args, **kwargs)
    finally:
        state["in_eval"] = False


real_adam_step = torch.optim.Adam.step


def adam_step(self, *args, **kwargs):
    if event("update"):
        die()
    return real_adam_step(self, *args, **kwargs)


real_append = persistence.MetricsCSV.append


def append(self, rows):
    real_append(self, rows)
    if event("metrics"):
        die()


real_save = torch.save


def save(obj, f, *args, **kwargs):
    name = str(getattr(f, "name", f))
    phase = {"checkpoint.pt.tmp": "checkpoint", "actor.pt.tmp": "policy"}.get(Path(name).name)
    if phase is None or not event(phase):
        return real_save(obj, f, *args, **kwargs)
    buffer = io.BytesIO()
    real_save(obj, buffer, *args, **kwargs)
    data = buffer.getvalue()
    f.write(data[: len(data) // 3])  # a third of the file reaches the disk, then the process dies
    f.flush()
    os.fsync(f.fileno())
    die()


real_replace = os.replace


def replace(src, dst, *args, **kwargs):
    if str(src).endswith(".tmp") and event("replace"):
        die()
    real_replace(src, dst, *args, **kwargs)
    if Path(dst).name == CHECKPOINT_FILE:
        state["checkpoints"] += 1


if __name__ == "__main__":
    for env_cls in (GyreEnv, KSEnv):
        wrap_step(env_cls)
    training_run.evaluate = evaluate
    torch.optim.Adam.step = adam_step
    persistence.MetricsCSV.append = append
    torch.save = save
    os.replace = replace
    sys.argv = [str(ROOT / "train.py"), *sys.argv[1:]]
    runpy.run_path(str(ROOT / "train.py"), run_name="__main__")

"""Resume under random kills: a smoke run SIGKILLed at 10 seeded random moments ends as the uninterrupted one.

Each moment is an event of the run (``tests/kill_runner.py``): a collection step, an evaluation step, an
optimiser step, the gap between ``metrics.csv`` and the checkpoint, the middle of writing ``actor.pt`` or
``checkpoint.pt``, the rename of a temporary file. The moments are drawn among the events that the resumed
process will meet: a run resumed from checkpoint ``i`` replays the uninterrupted run's events after its
``i``-th checkpoint, which a trace of the uninterrupted run records.
"""

from __future__ import annotations

import csv
import json
import os
import random
import signal
import subprocess
import sys
from pathlib import Path

import pytest
import torch

ROOT = Path(__file__).resolve().parents[1]
RUNNER = ROOT / "tests" / "kill_runner.py"
PHASES = ("env_step", "eval_step", "update", "metrics", "policy", "checkpoint", "replace")
ARGS = ["protocol=smoke", "agent=td3", "resume=auto", "logger.progress=false", "logger.wandb.mode=disabled"]


def run(run_dir: Path, **env: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, str(RUNNER), *ARGS, f"hydra.run.dir={run_dir}"],
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", **env},
        capture_output=True,
        text=True,
        timeout=300,
    )


def rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        table = list(csv.DictReader(fh))
    for row in table:
        row.pop("seconds")  # wall time: the one column that may differ
    return table


def summary(path: Path) -> dict:
    data = json.loads(path.read_text())
    for key in ("seconds", "code"):  # wall time, and the git version: others may commit while the test runs
        data.pop(key, None)
    return data


def checkpoints_written(run_dir: Path) -> int:
    """The iteration of the run's last complete checkpoint (0 without one): where a resumed process starts."""
    path = run_dir / "checkpoint.pt"
    return torch.load(path, weights_only=True)["progress"]["iteration"] if path.exists() else 0


@pytest.mark.slow
def test_smoke_run_killed_at_ten_random_moments_resumes_to_the_same_metrics(tmp_path):
    reference_dir, trace = tmp_path / "reference", tmp_path / "trace.txt"
    done = run(reference_dir, KILL_TRACE=str(trace))
    assert done.returncode == 0, done.stderr[-3000:]
    events = [(phase, int(label)) for phase, label in (line.split() for line in trace.read_text().splitlines())]
    assert {phase for phase, _ in events} == set(PHASES), "the trace misses a phase: a hook no longer fires"

    rng = random.Random(11)
    # Every phase at least once, 3 more drawn at random; an evaluation and a checkpoint write come first, while
    # the run is young enough to have both ahead of it.
    others = [p for p in PHASES if p not in ("eval_step", "checkpoint")]
    others += rng.choices(PHASES, k=10 - len(PHASES))
    wanted = rng.sample(["eval_step", "checkpoint"], 2) + rng.sample(others, len(others))
    run_dir, kills, tmp_left = tmp_path / "killed", [], False
    for phase in wanted:
        start = checkpoints_written(run_dir)
        ahead = [p for p, label in events if label >= start]  # the events the resumed process will meet, in order
        if phase not in ahead:  # e.g. no evaluation is left after the last checkpoint: another moment
            phase = rng.choice(sorted(set(ahead)))
        k = rng.randint(1, ahead.count(phase))
        result = run(run_dir, KILL_AT=f"{phase}:{k}")
        assert result.returncode == -signal.SIGKILL, f"{phase}:{k} from checkpoint {start}: {result.stderr[-3000:]}"
        kills.append((phase, k, start))
        tmp_left = tmp_left or any(run_dir.rglob("*.tmp"))
    assert {phase for phase, _, _ in kills} >= {"eval_step", "checkpoint"}
    assert tmp_left, f"no kill left a half-written temporary file: {kills}"

    finished = run(run_dir)
    assert finished.returncode == 0, finished.stderr[-3000:]
    assert rows(run_dir / "metrics.csv") == rows(reference_dir / "metrics.csv"), kills
    assert summary(run_dir / "summary.json") == summary(reference_dir / "summary.json"), kills
    assert not list(run_dir.rglob("*.tmp")), f"stray temporary files after {kills}"

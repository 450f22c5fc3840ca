"""A full disk loses nothing, and one writer per run folder.

The faults are real: the trainer runs as a user runs it (``python train.py`` in a subprocess) under a file-size
limit (``RLIMIT_FSIZE``; Python ignores ``SIGXFSZ``, so the write that crosses the limit returns ``EFBIG``), and
a second trainer starts on the folder of a running one. No function of the library is mocked. Tests run as
root, where ``chmod`` does not stop a write: the file-size limit stands for a full disk or a folder that became
unwritable, and ``/proc`` (``test_untrusted_files.py``) for a folder that cannot be created.
"""

from __future__ import annotations

import csv
import errno
import os
import resource
import signal
import subprocess
import sys
import time
from contextlib import contextmanager
from pathlib import Path

import pytest
import torch
from smoke_config import ROOT, make_cfg
from test_bad_input import one_error_line, snapshot

from hyperrl.agents.policy import load_policy, read_checkpoint
from hyperrl.common.files import save_atomically
from hyperrl.training.lock import LOCK_FILE, RunFolderLock
from hyperrl.training.persistence import MetricsCSV
from hyperrl.training.train import train

TINY = ["agent=td3", "agent.hidden=[16,16]"]
ARGS = ["protocol=smoke", *TINY, "device=cpu", "logger.wandb.mode=disabled", "logger.progress=false"]


def train_py(run_dir: Path, *extra: str, file_size_limit: int | None = None, wait: bool = True):
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (file_size_limit, file_size_limit))

    command = [sys.executable, str(ROOT / "train.py"), *ARGS, *extra, f"hydra.run.dir={run_dir}"]
    options = dict(
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1", "WANDB_MODE": "disabled", "PYTHONPATH": str(ROOT)},
        preexec_fn=limit if file_size_limit is not None else None,
        text=True,
    )
    if not wait:
        return subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, **options)
    return subprocess.run(command, capture_output=True, timeout=300, **options)


def rows_but_seconds(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


@pytest.fixture(scope="module")
def lone_run(tmp_path_factory) -> Path:
    """The uninterrupted run every faulty one must end up equal to."""
    run_dir = tmp_path_factory.mktemp("lone") / "run"
    train(make_cfg(*TINY), run_dir)
    return run_dir


def test_checkpoint_write_failing_for_lack_of_space_loses_nothing_and_resumes(lone_run, tmp_path):
    run_dir = tmp_path / "run"
    # The first checkpoint (warm-up, no optimiser state yet) fits; the second, with Adam's moments, does not.
    limit = (lone_run / "checkpoint.pt").stat().st_size - 1024
    result = train_py(run_dir, file_size_limit=limit)
    assert result.returncode == 2
    line = one_error_line(result.stderr)
    assert line.startswith(f"error: cannot write {run_dir / 'checkpoint.pt'}: [Errno 27] File too large")
    assert "resume=true continues" in line
    # The previous checkpoint and policy file are whole; no temporary file; metrics.csv has whole rows only.
    checkpoint = read_checkpoint(run_dir / "checkpoint.pt")
    assert checkpoint["progress"]["iteration"] == 1
    assert load_policy(run_dir).record["episodes"] in (2, 4)
    assert not [p.name for p in run_dir.rglob("*.tmp*")]
    assert not (run_dir / "summary.json").exists()
    data = (run_dir / "metrics.csv").read_bytes()
    assert data.endswith(b"\r\n")  # csv's line ends: the last row is whole
    assert rows_but_seconds(run_dir / "metrics.csv") == rows_but_seconds(lone_run / "metrics.csv")[:4]
    # Once the disk has room, the same command with resume=true ends as the uninterrupted run.
    resumed = train_py(run_dir, "resume=true")
    assert resumed.returncode == 0, resumed.stderr
    assert rows_but_seconds(run_dir / "metrics.csv") == rows_but_seconds(lone_run / "metrics.csv")


@contextmanager
def file_size_limit(limit: int):
    """``RLIMIT_FSIZE`` in this process for the block (Python ignores SIGXFSZ: a write past it returns EFBIG)."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    resource.setrlimit(resource.RLIMIT_FSIZE, (limit, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))


def test_metrics_rows_are_appended_whole_or_not_at_all(tmp_path):
    metrics = MetricsCSV(tmp_path / "metrics.csv", keep_rows=None)
    metrics.append([{"episode": 1, "return": -1.5}])
    before = metrics.path.read_bytes()
    rows = [{"episode": e, "return": -1.25, "frames": 10 * e} for e in range(2, 40)]
    with file_size_limit(len(before) + 100), pytest.raises(OSError) as err:  # a few rows fit, then EFBIG
        metrics.append(rows)
    assert err.value.errno == errno.EFBIG and err.value.filename == str(metrics.path)
    assert metrics.path.read_bytes() == before
    metrics.append(rows)  # room again: the same rows, whole
    assert [r["episode"] for r in csv.DictReader(open(metrics.path, newline=""))] == [str(e) for e in range(1, 40)]


def test_a_failing_atomic_save_keeps_the_previous_file_and_leaves_no_temporary(tmp_path):
    path = tmp_path / "checkpoint.pt"
    save_atomically({"step": torch.tensor(1)}, path)
    before = path.read_bytes()
    with file_size_limit(len(before) + 100), pytest.raises(OSError) as err:
        save_atomically({"step": torch.tensor(2), "buffer": torch.zeros(10_000)}, path)
    assert err.value.errno == errno.EFBIG and err.value.filename == str(path)
    assert path.read_bytes() == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["checkpoint.pt"]


def test_evaluate_output_write_failing_is_one_line_and_leaves_no_partial_file(lone_run, tmp_path):
    out = tmp_path / "out"
    command = [sys.executable, "-m", "hyperrl.evaluate", str(lone_run), "--out", str(out), "--cells", "2"]
    command += ["--episodes-per-cell", "1", "--max-steps", "4", "--no-rollouts"]

    def limit() -> None:
        resource.setrlimit(resource.RLIMIT_FSIZE, (4096, 4096))  # the map figures are larger

    result = subprocess.run(
        command,
        cwd=ROOT,
        env={**os.environ, "OMP_NUM_THREADS": "1", "PYTHONPATH": str(ROOT)},
        preexec_fn=limit,
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]  # after the progress lines
    assert len(errors) == 1 and result.stderr.rstrip().endswith(errors[0])
    line = errors[0]
    assert line.startswith(f"error: cannot write {out / 'maps'}") and line.endswith("[Errno 27] File too large")
    assert not [p.name for p in out.rglob("*") if p.is_file()]  # no half-written figure, no temporary file


def test_a_second_trainer_on_a_folder_in_use_is_refused(lone_run, tmp_path):
    run_dir = tmp_path / "run"
    first = train_py(run_dir, wait=False)
    try:
        deadline = time.monotonic() + 240
        lock = run_dir / LOCK_FILE
        while not (lock.exists() and lock.read_text().strip() == str(first.pid)):
            assert first.poll() is None, first.stderr.read()
            assert time.monotonic() < deadline, "the first run never took its lock"
            time.sleep(0.05)
        first.send_signal(signal.SIGSTOP)  # holds the lock, and the folder stays as it is while the second runs
        before = snapshot(run_dir)
        second = train_py(run_dir, "resume=auto")
        after = snapshot(run_dir)
        first.send_signal(signal.SIGCONT)
        assert second.returncode == 2
        line = one_error_line(second.stderr)
        assert f"run folder {run_dir} is in use by another trainer (pid {first.pid})" in line
        assert after == before  # the second wrote nothing
        assert first.wait(timeout=240) == 0, first.stderr.read()
    finally:
        first.kill()
    assert rows_but_seconds(run_dir / "metrics.csv") == rows_but_seconds(lone_run / "metrics.csv")


def test_the_lock_of_a_killed_run_does_not_block_the_next(tmp_path):
    script = (
        "import sys, time; from pathlib import Path; from hyperrl.training.lock import RunFolderLock\n"
        "with RunFolderLock(Path(sys.argv[1])):\n    print('held', flush=True); time.sleep(600)\n"
    )
    holder = subprocess.Popen(
        [sys.executable, "-c", script, str(tmp_path)], cwd=ROOT, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(RuntimeError, match=f"pid {holder.pid}"):
            RunFolderLock(tmp_path).__enter__()
    finally:
        holder.kill()
        holder.wait()
    with RunFolderLock(tmp_path):  # SIGKILL left the file; the kernel released the lock
        assert (tmp_path / LOCK_FILE).read_text().strip() == str(os.getpid())

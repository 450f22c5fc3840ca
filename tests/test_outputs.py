"""No output replaced unasked: every command that writes ``--out`` refuses a folder of another command's outputs or
of its own on other inputs (one line, before any work, the folder left byte for byte), regenerates its own, and
replaces them with ``--overwrite``; the rules themselves on :mod:`hyperrl.common.outputs`.
"""

from __future__ import annotations

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest
from smoke_config import ROOT
from test_bad_input import one_error_line, snapshot

from hyperrl.common.errors import ConfigError
from hyperrl.common.outputs import MANIFEST_FILE, Outputs, check_outputs, record_outputs, staged_outputs

RUNS = ROOT / "docs/results/cpu-quick/runs/gyre_param"
RUN_A, RUN_B = str(RUNS / "td3/seed0"), str(RUNS / "td3_nomu/seed0")
MAPS = Outputs("maps-command", ("table.csv", "*.png", "maps/*.png"))
OTHER = Outputs("other-command", ("other.csv",))


def write(out: Path, outputs: Outputs, inputs: dict, files: dict[str, str], overwrite: bool = False) -> None:
    """What every command does: check, then write its files through the staging folder."""
    check_outputs(out, outputs, inputs, overwrite)
    with staged_outputs(out) as scratch:
        for name, text in files.items():
            (scratch / name).parent.mkdir(parents=True, exist_ok=True)
            (scratch / name).write_text(text)


def manifest(out: Path) -> dict:
    return json.loads((out / MANIFEST_FILE).read_text())


# ---------------------------------------------------------------------------- the rules
def test_same_inputs_regenerate_and_drop_their_own_stale_files(tmp_path):
    out = tmp_path / "out"
    write(out, MAPS, {"runs": ["a"]}, {"table.csv": "1", "maps/a.png": "x", "maps/b.png": "y"})
    (out / "notes.txt").write_text("mine")  # not the command's: left alone
    write(out, MAPS, {"runs": ["a"]}, {"table.csv": "2", "maps/a.png": "z"})
    assert snapshot(out) == {MANIFEST_FILE: (out / MANIFEST_FILE).read_bytes(), "table.csv": b"2",
                             "maps/a.png": b"z", "notes.txt": b"mine"}  # fmt: skip
    assert manifest(out)["parts"][""] == {"inputs": {"runs": ["a"]}, "files": ["maps/a.png", "table.csv"]}


def test_other_inputs_or_another_command_are_refused_and_change_nothing(tmp_path):
    out = tmp_path / "out"
    write(out, MAPS, {"runs": ["a"], "cells": 3}, {"table.csv": "1"})
    before = snapshot(out)
    with pytest.raises(ConfigError, match=r"outputs of maps-command for other inputs \(cells: 3 there, 5 now\)"):
        check_outputs(out, MAPS, {"runs": ["a"], "cells": 5})
    with pytest.raises(ConfigError, match=r"outputs of maps-command \(table.csv\); give another --out, or --overwrite"):
        check_outputs(out, OTHER, {})
    assert snapshot(out) == before


def test_overwrite_removes_the_listed_outputs_only(tmp_path):
    out = tmp_path / "out"
    write(out, MAPS, {"runs": ["a"]}, {"table.csv": "1", "maps/a.png": "x"})
    (out / "notes.txt").write_text("mine")
    write(out, OTHER, {}, {"other.csv": "o"}, overwrite=True)
    assert sorted(snapshot(out)) == [MANIFEST_FILE, "notes.txt", "other.csv"]  # maps/ went with its file
    assert manifest(out)["command"] == "other-command"


def test_a_folder_without_manifest(tmp_path):
    out = tmp_path / "out"
    (out / "maps").mkdir(parents=True)
    for name in ("table.csv", "a.png", "maps/x.png"):  # exactly the names the command writes: its earlier outputs
        (out / name).write_text("old")
    (out / "estimator_w20").mkdir()
    (out / "estimator_w20" / "estimator.pt").write_text("another folder's")  # a subfolder it does not write
    write(out, MAPS, {"runs": ["a"]}, {"table.csv": "new"})
    assert (out / "a.png").read_text() == "old" and manifest(out)["parts"][""]["files"] == ["table.csv"]

    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    (other / "a.png").write_text("a figure")  # a name the command writes, but not its main file
    with pytest.raises(ConfigError, match=r"holds files that are not outputs of maps-command \(notes.txt\)"):
        check_outputs(other, MAPS, {})
    with pytest.raises(ConfigError, match="not outputs of maps-command"):
        check_outputs(tmp_path / "other", Outputs("maps-command", ("table.csv", "*.png", "*.txt")), {})
    write(other, MAPS, {}, {"table.csv": "t", "a.png": "new"}, overwrite=True)  # beside them: same names replaced
    assert snapshot(other)["notes.txt"] == b"mine" and snapshot(other)["a.png"] == b"new"


def test_subcommands_share_a_folder_each_with_its_inputs(tmp_path):
    names = ("accuracy_*.csv", "robustness.csv", "log.jsonl")
    accuracy = Outputs("estimation", names, main=("accuracy_*.csv",), part="accuracy")
    robustness = Outputs("estimation", names, main=("robustness.csv", "log.jsonl"), part="robustness",
                         in_place=("log.jsonl",))  # fmt: skip
    out = tmp_path / "out"
    write(out, accuracy, {"windows": [5]}, {"accuracy_gyre.csv": "a"})
    check_outputs(out, robustness, {"runs": ["a"]})
    out.joinpath("log.jsonl").write_text("measured\n")  # written in place as it works
    with staged_outputs(out) as scratch:
        (scratch / "robustness.csv").write_text("r")
    parts = manifest(out)["parts"]
    assert parts["robustness"]["files"] == ["log.jsonl", "robustness.csv"] and "accuracy" in parts
    with pytest.raises(ConfigError, match="estimation robustness for other inputs"):
        check_outputs(out, robustness, {"runs": ["b"]})
    check_outputs(out, accuracy, {"windows": [5]})  # each part regenerates its own


def test_a_damaged_manifest_is_refused_and_a_record_needs_a_claim(tmp_path):
    out = tmp_path / "out"
    out.mkdir()
    (out / MANIFEST_FILE).write_text("{not json")
    with pytest.raises(ConfigError, match="cannot be read"):
        check_outputs(out, MAPS, {})
    record_outputs(tmp_path / "unchecked", ["x"])  # no claim: nothing written
    assert not (tmp_path / "unchecked").exists()


# ---------------------------------------------------------------------------- every command line
def _peer():
    spec = importlib.util.spec_from_file_location("sb3_peer", ROOT / "benchmarks" / "sb3_peer.py")
    module = importlib.util.module_from_spec(spec)
    sys.modules["sb3_peer"] = module  # its dataclass looks itself up there
    spec.loader.exec_module(module)
    return module


def _gap():
    sys.path.insert(0, str(ROOT / "examples" / "reaction_diffusion"))
    spec = importlib.util.spec_from_file_location("rd_gap", ROOT / "examples" / "reaction_diffusion" / "gap.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _report_roots(tmp_path: Path) -> tuple[str, str]:
    from test_report import EPISODES, write_run

    for name in ("a", "b"):
        write_run(tmp_path / name / "td3" / "seed0", "gyre_param", "td3", "quick", 0, [-1.0] * EPISODES, [-1.0] * 3)
    return str(tmp_path / "a"), str(tmp_path / "b")


TINY_MPC = ["--mpc-horizon", "8", "--mpc-iterations", "1", "--mpc-candidates", "4", "--mpc-elites", "2"]


def _commands(tmp_path: Path) -> dict:
    """Each command's ``main`` and its argument lists on inputs A and B, all as cheap as the command allows."""
    from hyperrl.control.command import main as control
    from hyperrl.estimation.command import main as estimation
    from hyperrl.evaluation.command import main as evaluate
    from hyperrl.report import main as report

    fit = ["fit", "--env", "gyre_param", "--episodes", "4", "--epochs", "1", "--hidden", "4", "--max-steps", "8"]
    accuracy = ["accuracy", "--env", "gyre_param", "--episodes", "2", "--iterations", "0", "--starts", "1",
                "--max-steps", "8", "--windows"]  # fmt: skip
    robustness = ["robustness", "--episodes", "2", "--max-steps", "4", "--sigmas", "0", "--sources"]
    root_a, root_b = _report_roots(tmp_path)
    quick = ["--cells", "1", "--episodes-per-cell", "1", "--max-steps", "3", "--no-rollouts"]
    return {
        "evaluate": (evaluate, [RUN_A, *quick], [RUN_B, *quick]),
        "control": (control, [RUN_A, "--episodes", "1", "--max-steps", "3", "--open-loop", "no", *TINY_MPC],
                    [RUN_B, "--episodes", "1", "--max-steps", "3", "--open-loop", "no", *TINY_MPC]),
        "report": (report, [root_a, "--reps", "20"], [root_b, "--reps", "20"]),
        "estimation fit": (estimation, [*fit, "--window", "4"], [*fit, "--window", "3"]),
        "estimation accuracy": (estimation, [*accuracy, "4"], [*accuracy, "3"]),
        "estimation robustness": (estimation, [*robustness[:1], RUN_A, *robustness[1:]],
                                  [*robustness[:1], RUN_B, *robustness[1:]]),
    }  # fmt: skip


@pytest.mark.parametrize(
    "command",
    ["evaluate", "control", pytest.param("report", marks=pytest.mark.slow), "estimation fit", "estimation accuracy",
     "estimation robustness"],
)  # fmt: skip
def test_a_command_refuses_other_inputs_regenerates_its_own_and_overwrites_when_asked(
    tmp_path, capsys, monkeypatch, command
):
    monkeypatch.chdir(ROOT)
    main, argv_a, argv_b = _commands(tmp_path)[command]
    out = tmp_path / "out"
    assert main([*argv_a, "--out", str(out)]) == 0
    before = snapshot(out)
    (entry_a,) = manifest(out)["parts"].values()
    capsys.readouterr()
    with pytest.raises(SystemExit) as err:
        main([*argv_b, "--out", str(out)])
    line = one_error_line(capsys.readouterr().err)
    assert err.value.code == 2 and "for other inputs" in line and "--overwrite" in line, line
    assert snapshot(out) == before  # byte for byte
    assert main([*argv_a, "--out", str(out)]) == 0  # the same command on the same inputs: regenerated
    assert manifest(out)["parts"] == json.loads(before[MANIFEST_FILE])["parts"]
    assert main([*argv_b, "--out", str(out), "--overwrite"]) == 0
    (entry_b,) = manifest(out)["parts"].values()
    assert entry_b["inputs"] != entry_a["inputs"] and all((out / name).is_file() for name in entry_b["files"])
    assert not [name for name in set(entry_a["files"]) - set(entry_b["files"]) if (out / name).exists()]


def test_commands_refuse_each_others_folders(tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(ROOT)
    commands = _commands(tmp_path)
    evaluate, argv, _ = commands["evaluate"]
    out = tmp_path / "out"
    assert evaluate([*argv, "--out", str(out)]) == 0
    (out / "notes.txt").write_text("mine")
    before = snapshot(out)
    for name in ("control", "report", "estimation accuracy"):
        main, argv_other, _ = commands[name]
        capsys.readouterr()
        with pytest.raises(SystemExit):
            main([*argv_other, "--out", str(out)])
        line = one_error_line(capsys.readouterr().err)
        assert "holds the outputs of python -m hyperrl.evaluate (evaluation.json, generalization.csv" in line, line
        assert snapshot(out) == before
    control, argv_control, _ = commands["control"]
    assert control([*argv_control, "--out", str(out), "--overwrite"]) == 0
    left = set(snapshot(out))
    assert "notes.txt" in left and "generalization.csv" not in left and "oc_gap.csv" in left
    assert not (out / "maps").exists()  # evaluate's maps went with it


def test_the_example_and_the_benchmark_refuse_before_any_work(tmp_path, capsys, monkeypatch):
    """gap.py and sb3_peer.py: another command's folder is refused; the benchmark adds to its own folder."""
    out = tmp_path / "out"
    write(out, MAPS, {}, {"table.csv": "x"})
    before = snapshot(out)
    gap = _gap()
    with pytest.raises(SystemExit):
        gap.main([str(tmp_path / "no-runs-needed"), "--out", str(out)])
    assert "holds the outputs of maps-command" in one_error_line(capsys.readouterr().err)
    pytest.importorskip("stable_baselines3")
    peer = _peer()
    monkeypatch.setattr(peer, "train_seed", lambda *a, **k: pytest.fail("the benchmark trained on bad input"))
    with pytest.raises(SystemExit):
        peer.main(["--env", "gyre_param", "--seeds", "0", "--total-episodes", "20", "--out", str(out)])
    assert "holds the outputs of maps-command" in one_error_line(capsys.readouterr().err)
    assert snapshot(out) == before
    # Its own folder: a seed already in the CSV is skipped, and the manifest records the CSV.
    own = tmp_path / "sb3"
    own.mkdir()
    protocol = peer.quick_protocol(20, None)
    row = {column: "1" for column in peer.CSV_COLUMNS} | {
        "env": "gyre_param", "algo": "td3", "setting": "project", "seed": "0", "total_episodes": "20",
        "max_steps": str(protocol.episode_steps(peer.env_config("gyre_param")["max_steps"])),
    }  # fmt: skip
    peer.append_row(own / peer.CSV_NAME, row)
    for _ in range(2):
        assert peer.main(["--env", "gyre_param", "--seeds", "0", "--total-episodes", "20", "--out", str(own)]) == 0
    assert json.loads((own / MANIFEST_FILE).read_text())["parts"][""]["files"] == [peer.CSV_NAME]


@pytest.mark.slow
def test_the_cli_line_itself(tmp_path):
    """``python -m hyperrl.evaluate`` in a process of its own: the second call's one line, exit code 2."""
    out = tmp_path / "maps"
    quick = ["--cells", "1", "--episodes-per-cell", "1", "--max-steps", "3", "--no-rollouts", "--out", str(out)]
    run = [sys.executable, "-m", "hyperrl.evaluate"]
    assert subprocess.run([*run, RUN_A, *quick], capture_output=True, text=True, cwd=ROOT).returncode == 0
    before = snapshot(out)
    done = subprocess.run([*run, RUN_B, *quick], capture_output=True, text=True, cwd=ROOT)
    assert done.returncode == 2 and "for other inputs (runs differ" in one_error_line(done.stderr)
    assert snapshot(out) == before

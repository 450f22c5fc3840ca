"""Reports: every table column against a hand computation on synthetic run folders, and the command line."""

from __future__ import annotations

import csv
import difflib
import json
import math
import sys
from pathlib import Path

import numpy as np
import pytest

from hyperrl.report import (
    FEW_SEEDS,
    comparison_table,
    format_markdown,
    iqm_with_interval,
    load_runs,
    main,
    plot_curves,
    probability_of_improvement,
    results_table,
    select_runs,
)

# The issue's column list, written out here on purpose (not imported), so a renamed column fails.
ISSUE_COLUMNS = [
    "env",
    "agent",
    "seeds",
    "train_mean",
    "train_std",
    "eval_mean",
    "eval_std",
    "final_iqm",
    "final_iqm_low",
    "final_iqm_high",
    "p_improvement",
    "paper_train_mean",
    "paper_eval_mean",
]
WARMUP = 3
EPISODES = 12
EVAL_AT = (4, 8, 12)
REPS = 200  # the bootstrap's cost is linear in this; the tests need intervals, not precise ones


def write_run(folder, env, agent, protocol, seed, returns, evals, finished=True, actor_lr=1e-4):
    """A run folder as the trainer writes it: config.yaml, metrics.csv and (when finished) summary.json."""
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(
        f"env: {{name: {env}}}\n"
        f"agent: {{name: {agent}, actor_lr: {actor_lr}, critic_lr: 0.0003}}\n"
        f"protocol: {{name: {protocol}, total_episodes: {len(returns)}, warmup_episodes: {WARMUP}}}\n"
        f"seed: {seed}\n"
    )
    evals = dict(zip(EVAL_AT, evals, strict=True))
    with open(folder / "metrics.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["episode", "return", "state_cost", "action_cost", "eval_return_mean", "eval_return_std"])
        for episode, ret in enumerate(returns, start=1):
            ev = evals.get(episode)
            writer.writerow([episode, ret, -0.8 * ret, -0.2 * ret, "" if ev is None else ev, "" if ev is None else 1])
    if finished:
        evaluations = [
            {"episode": e, "eval_return_mean": v, "eval_return_std": 1.0, "eval_state_cost": -0.7 * v}
            for e, v in evals.items()
        ]
        summary = {"env": env, "agent": agent, "seed": seed, "evaluations": evaluations}
        (folder / "summary.json").write_text(
            json.dumps({**summary, "final_eval_return": evaluations[-1]["eval_return_mean"]})
        )


def synthetic_study(root, rng):
    """gyre_param: hyperl 5 seeds, td3 4 seeds, td3_hyperl_lr 3 seeds (quick); hyperl 2 seeds (paper protocol)."""
    data = {}
    for agent, protocol, seeds, level in [
        ("hyperl", "quick", 5, -100.0),
        ("td3", "quick", 4, -200.0),
        ("td3_hyperl_lr", "quick", 3, -150.0),
        ("hyperl", "paper", 2, -50.0),
    ]:
        for seed in range(seeds):
            # Warm-up episodes far below everything else: counting any of them moves train_mean by >1e4.
            returns = np.concatenate([np.full(WARMUP, -1e6), level + 30 * rng.standard_normal(EPISODES - WARMUP)])
            evals = level + 40 * rng.standard_normal(len(EVAL_AT))
            write_run(root / "gyre_param" / agent / protocol / f"seed{seed}", "gyre_param", agent, protocol, seed,
                      returns.tolist(), evals.tolist())  # fmt: skip
            data.setdefault((agent, protocol), []).append((returns, evals))
    return data


def hand_iqm(values):
    values = np.sort(values)
    cut = len(values) // 4  # 25% from each end, as scipy.stats.trim_mean rounds it down
    return values[cut : len(values) - cut].mean()


def hand_improvement(x, y):
    x, y = np.asarray(x)[:, None], np.asarray(y)[None, :]
    return float(((x > y) + 0.5 * (x == y)).mean())


def test_every_column_equals_a_hand_computation_with_the_warmup_excluded(tmp_path):
    data = synthetic_study(tmp_path, np.random.default_rng(0))
    runs = load_runs([tmp_path])
    assert len(runs) == 14 and all(r.finished for r in runs)
    table = {(row["agent"], row["protocol"]): row for row in results_table(runs, reps=REPS)}
    assert set(table) == set(data)  # the two protocols are never mixed
    finals = {key: np.array([evals[-1] for _, evals in seeds]) for key, seeds in data.items()}
    for key, seeds in data.items():
        row = table[key]
        train = np.array([returns[WARMUP:].mean() for returns, _ in seeds])
        evals = np.array([evals.mean() for _, evals in seeds])
        assert row["env"] == "gyre_param" and row["seeds"] == len(seeds)
        assert row["train_mean"] == pytest.approx(train.mean()) and row["train_std"] == pytest.approx(train.std())
        assert row["eval_mean"] == pytest.approx(evals.mean()) and row["eval_std"] == pytest.approx(evals.std())
        assert row["final_iqm"] == pytest.approx(hand_iqm(finals[key]))
        if len(seeds) < 3:  # the paper-protocol hyperl: two seeds give no interval, and the row says so
            assert math.isnan(row["final_iqm_low"]) and math.isnan(row["final_iqm_high"])
            assert row["note"] == FEW_SEEDS == "n < 3: no interval"
            continue
        assert row["note"] == ""
        # A percentile interval of the IQM lies within the scores and holds the point estimate.
        assert finals[key].min() <= row["final_iqm_low"] <= row["final_iqm"] <= row["final_iqm_high"]
        assert row["final_iqm_high"] <= finals[key].max()
    assert len(finals[("hyperl", "quick")]) == 5  # hand_iqm trims one seed from each end here, none for 3 seeds

    # P(hyperl improves on the agent) within the same protocol, against a direct pairwise count (no ties here).
    for agent in ("td3", "td3_hyperl_lr"):
        x, y = finals[("hyperl", "quick")], finals[(agent, "quick")]
        assert len(np.intersect1d(x, y)) == 0
        row = table[(agent, "quick")]
        assert row["p_improvement"] == pytest.approx(hand_improvement(x, y))
        assert 0 <= row["p_improvement_low"] <= row["p_improvement"] <= row["p_improvement_high"] <= 1
    assert math.isnan(table[("hyperl", "quick")]["p_improvement"])  # no row compares hyperl with itself

    # The paper's own numbers (Table 4, gyre param), and empty cells where the paper has none.
    assert table[("hyperl", "quick")]["paper_train_mean"] == -112.38
    assert table[("hyperl", "quick")]["paper_eval_mean"] == -110.06
    assert table[("td3", "quick")]["paper_eval_mean"] == -430.34
    assert math.isnan(table[("td3_hyperl_lr", "quick")]["paper_train_mean"])


def test_bootstrap_is_deterministic_by_seed(tmp_path):
    synthetic_study(tmp_path, np.random.default_rng(1))
    runs = load_runs([tmp_path])
    first, again = results_table(runs, reps=REPS, seed=0), results_table(runs, reps=REPS, seed=0)
    other = results_table(runs, reps=REPS, seed=1)
    bounds = ["final_iqm_low", "final_iqm_high", "p_improvement_low", "p_improvement_high"]

    def intervals(table):
        return [[row[k] for k in bounds] for row in table]

    np.testing.assert_array_equal(intervals(first), intervals(again))
    global_state = np.random.get_state()[1].copy()
    results_table(runs, reps=REPS)
    np.testing.assert_array_equal(np.random.get_state()[1], global_state)  # numpy's global RNG is left as it was
    assert not np.array_equal(np.nan_to_num(intervals(first)), np.nan_to_num(intervals(other)))
    # A row's interval depends on its own runs only: the same with the other agents removed.
    alone = results_table([r for r in runs if r.agent == "td3"], reps=REPS, seed=0)
    td3 = next(row for row in first if row["agent"] == "td3")
    assert (alone[0]["final_iqm_low"], alone[0]["final_iqm_high"]) == (td3["final_iqm_low"], td3["final_iqm_high"])


def test_statistics_helpers_against_direct_counts():
    x, y = np.array([3.0, 1.0, 4.0, 1.5]), np.array([2.0, 0.5, 3.5])
    p, low, high = probability_of_improvement(x, y, reps=REPS)
    assert p == pytest.approx(hand_improvement(x, y)) and low <= p <= high
    # With ties, each tied pair counts one half.
    tied = np.array([2.0, 1.0, 3.5])
    assert probability_of_improvement(x, tied, reps=REPS)[0] == pytest.approx(hand_improvement(x, tied))
    scores = np.array([-5.0, -1.0, -2.0, -100.0, -3.0, -4.0, -2.5, 7.0])
    iqm, low, high = iqm_with_interval(scores, reps=REPS)
    assert iqm == pytest.approx(np.sort(scores)[2:6].mean()) and low <= iqm <= high


def test_unfinished_runs_are_left_out_and_counted(tmp_path):
    rng = np.random.default_rng(2)
    for seed in range(2):
        write_run(tmp_path / f"s{seed}", "ks", "hyperl", "quick", seed, (-10 * rng.random(EPISODES)).tolist(),
                  [-3.0, -2.0, -1.0])  # fmt: skip
    write_run(tmp_path / "s2", "ks", "hyperl", "quick", 2, [-1.0] * EPISODES, [-50.0, -60.0, -70.0], finished=False)
    runs = load_runs([tmp_path])
    selected, notes = select_runs(runs)
    assert len(selected) == 2 and len(notes) == 1 and notes[0].startswith("1 unfinished runs")
    assert results_table(selected, reps=REPS)[0]["seeds"] == 2
    included, _ = select_runs(runs, include_unfinished=True)
    row = results_table(included, reps=REPS)[0]
    # The unfinished run's evaluations come from metrics.csv: (-2 -2 -60) / 3 over the three seeds.
    assert row["seeds"] == 3 and row["eval_mean"] == pytest.approx((-2.0 - 2.0 - 60.0) / 3)
    assert "1 unfinished runs (no summary.json) left out: ks/hyperl/quick/seed2" in format_markdown([], notes)


def test_repeated_seed_counts_once(tmp_path):
    for stamp, level in [("20260101-000000", -500.0), ("20260102-000000", -5.0)]:
        write_run(tmp_path / f"seed0_{stamp}", "gyre", "td3", "quick", 0, [level] * EPISODES, [level] * 3)
    selected, notes = select_runs(load_runs([tmp_path]))
    assert len(selected) == 1 and selected[0].training_score == -5.0  # the newest folder
    assert any("repeated seeds" in note for note in notes)


def test_cli_writes_tables_and_figures(tmp_path, capsys):
    synthetic_study(tmp_path / "runs", np.random.default_rng(3))
    write_run(tmp_path / "runs" / "unfinished", "gyre_param", "td3", "quick", 9, [-1.0] * EPISODES, [-1.0] * 3,
              finished=False)  # fmt: skip
    out = tmp_path / "out"
    assert main([str(tmp_path / "runs"), "--out", str(out), "--smooth", "2", "--reps", str(REPS)]) == 0
    with open(out / "results.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[: len(ISSUE_COLUMNS)] == ISSUE_COLUMNS
    sensitivity = next(r for r in rows if r["agent"] == "td3_hyperl_lr")
    assert sensitivity["paper_train_mean"] == "" and sensitivity["paper_eval_mean"] == ""
    md = (out / "results.md").read_text()
    assert md.index("| hyperl |") < md.index("| td3 |") < md.index("td3_hyperl_lr (sensitivity)")
    assert "`td3_hyperl_lr`: sensitivity row" in md
    assert "1 unfinished runs (no summary.json) left out" in md
    assert "## gyre_param (protocol quick" in md and "## gyre_param (protocol paper" in md
    for protocol in ("quick", "paper"):
        assert (out / f"curves_gyre_param_{protocol}.png").stat().st_size > 10_000
    assert "14 runs (1 left out)" in capsys.readouterr().out
    assert not list(tmp_path.glob(".report-*"))  # the scratch folder is gone


def test_plot_curves_one_figure_per_env_and_protocol(tmp_path):
    synthetic_study(tmp_path / "runs", np.random.default_rng(4))
    paths = plot_curves(load_runs([tmp_path / "runs"]), tmp_path / "fig", smooth=3)
    assert sorted(p.name for p in paths) == ["curves_gyre_param_paper.png", "curves_gyre_param_quick.png"]


def test_plot_curves_keeps_a_linear_cost_axis_where_a_cost_is_negative(tmp_path, recwarn):
    """A gymnasium task's state cost is its negated reward, negative where the task goes well: no log axis."""
    for seed in range(3):
        returns = [1000.0 + 100 * seed + 10 * e for e in range(EPISODES)]
        write_run(tmp_path / "runs" / f"seed{seed}", "cheetah_param", "td3", "quick", seed, returns, [2000.0] * 3)
    plot_curves(load_runs([tmp_path / "runs"]), tmp_path / "fig", smooth=3)
    assert not [w for w in recwarn if "log-scaled" in str(w.message)]


@pytest.mark.parametrize("finished", [None, False])
def test_cli_fails_in_one_line_without_runs(tmp_path, capsys, finished):
    study = tmp_path / "study"
    study.mkdir()
    if finished is not None:  # a study folder whose only run has not finished yet
        write_run(study / "seed0", "ks", "td3", "quick", 0, [-1.0] * EPISODES, [-1.0] * 3, finished=finished)
    with pytest.raises(SystemExit) as err:
        main([str(study), "--out", str(tmp_path / "out")])
    assert err.value.code == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("error: ")
    assert not (tmp_path / "out").exists()


def test_comparisons_equal_a_direct_count_and_reach_the_cli(tmp_path):
    rng = np.random.default_rng(5)
    finals = {}
    for agent, seeds, level in [("hyperl_sac", 5, -90.0), ("sac", 5, -120.0), ("hyperl", 5, -100.0)]:
        for seed in range(seeds):
            evals = level + 40 * rng.standard_normal(len(EVAL_AT))
            write_run(tmp_path / "runs" / agent / f"seed{seed}", "ks_param", agent, "quick", seed,
                      [-1.0] * EPISODES, evals.tolist())  # fmt: skip
            finals.setdefault(agent, []).append(evals[-1])
    runs = load_runs([tmp_path / "runs"])
    table = comparison_table(runs, results_table(runs, reps=REPS), reps=REPS)
    # sac against td3 has no td3 runs, so it is left out
    assert [(r["x"], r["y"]) for r in table] == [("hyperl_sac", "sac"), ("hyperl_sac", "hyperl")]
    for row in table:
        assert row["p_improvement"] == pytest.approx(hand_improvement(finals[row["x"]], finals[row["y"]]))
        assert 0 <= row["p_improvement_low"] <= row["p_improvement"] <= row["p_improvement_high"] <= 1
        assert row["final_iqm_x"] == pytest.approx(hand_iqm(np.array(finals[row["x"]])))
        assert (row["seeds_x"], row["seeds_y"]) == (5, 5)
    out = tmp_path / "out"
    assert main([str(tmp_path / "runs"), "--out", str(out), "--reps", str(REPS)]) == 0
    with open(out / "comparisons.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert [(r["x"], r["y"]) for r in rows] == [("hyperl_sac", "sac"), ("hyperl_sac", "hyperl")]
    assert (
        "| ks_param | quick | does the hypernetwork help SAC? | hyperl_sac (5) | sac (5) |"
        in (out / "results.md").read_text()
    )


def test_without_rliable_the_report_says_how_to_install_it_before_any_work(tmp_path, capsys, monkeypatch):
    import hyperrl.report.command as command

    for name in ("rliable", "rliable.library", "rliable.metrics"):  # what an import finds where it is not installed
        monkeypatch.setitem(sys.modules, name, None)
    monkeypatch.setattr(command, "load_runs", lambda *_: pytest.fail("the report read runs without rliable"))
    synthetic_study(tmp_path / "runs", np.random.default_rng(6))
    with pytest.raises(SystemExit) as err:
        main([str(tmp_path / "runs"), "--out", str(tmp_path / "out")])
    assert err.value.code == 2
    assert capsys.readouterr().err == "error: the report needs rliable: pip install -e '.[report]'\n"
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------------------- the report, byte for byte
EXPECTED = Path(__file__).parent / "data" / "report"
REPORT_FILES = ("results.csv", "comparisons.csv", "results.md")


def fixture_study(root):
    """Small, fixed runs without random numbers (the same tree on every machine), two tasks.

    gyre_param: hyperl 3 seeds, td3 4, hyperl_sac 5, sac 2 and hyperl_bf16 1 (rows and comparisons without an
    interval), and an unfinished td3 seed. ks_param: hyperl 2 seeds (no P(hyperl > agent) anywhere), td3 3.
    """
    for env, agent, seeds, level in [
        ("gyre_param", "hyperl", 3, -100.0),
        ("gyre_param", "td3", 4, -180.0),
        ("gyre_param", "hyperl_sac", 5, -90.0),
        ("gyre_param", "sac", 2, -120.0),
        ("gyre_param", "hyperl_bf16", 1, -80.0),  # the best scores of its table, and still not in bold
        ("ks_param", "hyperl", 2, -500.0),
        ("ks_param", "td3", 3, -4000.0),
    ]:
        for seed in range(seeds):
            returns = [level + (7 * seed + 3 * episode) % 11 - 5.0 for episode in range(EPISODES)]
            returns[:WARMUP] = [10 * level] * WARMUP
            evals = [level + 0.25 * ((5 * seed + 3 * k + len(agent)) % 9) - 1.0 for k in range(len(EVAL_AT))]
            write_run(root / env / agent / f"seed{seed}", env, agent, "quick", seed, returns, evals)
    write_run(root / "gyre_param" / "td3" / "seed9", "gyre_param", "td3", "quick", 9, [-1.0] * EPISODES, [-1.0] * 3,
              finished=False)  # fmt: skip


def assert_same_bytes(produced: Path, expected: Path) -> None:
    """Byte for byte (line ends included), with a readable diff when they differ."""
    if produced.read_bytes() != expected.read_bytes():
        old, new = expected.read_text().splitlines(), produced.read_text().splitlines()
        diff = difflib.unified_diff(old, new, str(expected), "regenerated", lineterm="")
        pytest.fail(f"{expected.name}: the regenerated report differs from {expected}:\n" + "\n".join(list(diff)[:40]))


def write_fixture_report(runs, out) -> None:
    assert main([str(runs), "--out", str(out), "--smooth", "2", "--reps", str(REPS)]) == 0


def test_report_of_a_fixed_tree_is_byte_identical_to_the_committed_one(tmp_path, capsys):
    # The committed report of docs/results/ is made the same way, from its committed runs. After a deliberate
    # change of the report's output, write the expected files again with `python tests/test_report.py`.
    fixture_study(tmp_path / "runs")
    write_fixture_report(tmp_path / "runs", tmp_path / "a")
    write_fixture_report(tmp_path / "runs", tmp_path / "b")
    capsys.readouterr()
    for name in [*REPORT_FILES, "curves_gyre_param_quick.png", "curves_ks_param_quick.png"]:
        assert (tmp_path / "a" / name).read_bytes() == (tmp_path / "b" / name).read_bytes(), name
    for name in REPORT_FILES:
        assert_same_bytes(tmp_path / "a" / name, EXPECTED / name)

    # What the expected files say, read here so that they cannot be rewritten wrongly unnoticed.
    with open(EXPECTED / "results.csv", newline="") as fh:
        rows = {(r["env"], r["agent"]): r for r in csv.DictReader(fh)}
    for key in [("gyre_param", "sac"), ("gyre_param", "hyperl_bf16"), ("ks_param", "hyperl")]:
        row = rows[key]
        assert int(row["seeds"]) < 3 and row["note"].startswith(FEW_SEEDS) and row["final_iqm"] != "", key
        assert row["final_iqm_low"] == row["final_iqm_high"] == row["p_improvement"] == "", key
    assert rows[("ks_param", "td3")]["note"] == "hyperl n < 3: no P(hyperl > agent)"
    assert rows[("ks_param", "td3")]["final_iqm_low"] != "" and rows[("ks_param", "td3")]["p_improvement"] == ""
    assert all(rows[(e, a)]["note"] == "" for e, a in [("gyre_param", "td3"), ("gyre_param", "hyperl_sac")])
    assert rows[("gyre_param", "td3")]["p_improvement"] != "" and rows[("gyre_param", "td3")]["seeds"] == "4"
    with open(EXPECTED / "comparisons.csv", newline="") as fh:
        comparisons = {(r["env"], r["x"], r["y"]): r for r in csv.DictReader(fh)}
    assert comparisons[("gyre_param", "hyperl_sac", "hyperl")]["note"] == ""
    assert comparisons[("gyre_param", "hyperl_sac", "hyperl")]["p_improvement"] != ""
    for key in [("gyre_param", "hyperl_sac", "sac"), ("gyre_param", "hyperl_bf16", "hyperl")]:
        assert comparisons[key]["note"] == FEW_SEEDS and comparisons[key]["p_improvement"] == "", key
    md = (EXPECTED / "results.md").read_text()
    bf16 = next(line for line in md.splitlines() if line.startswith("| hyperl_bf16 | 1 |"))
    assert "(n < 3: no interval)" in bf16 and "[" not in bf16 and "**" not in bf16
    assert "| hyperl | 2 |" in md  # ks_param's reference: its own P cell is only a dash, as with any seeds
    assert next(line for line in md.splitlines() if line.startswith("| hyperl | 2 |")).count("n < 3") == 1
    assert "1 unfinished runs (no summary.json) left out: gyre_param/td3/quick/seed9" in md


@pytest.mark.slow
def test_committed_report_matches_the_committed_runs(tmp_path, capsys):
    """The README's command on the committed runs gives the committed tables (about 2 min of one core)."""
    study = Path(__file__).resolve().parents[1] / "docs" / "results" / "cpu-quick"
    assert main([str(study / "runs"), "--out", str(tmp_path / "report")]) == 0
    capsys.readouterr()
    for name in REPORT_FILES:
        assert_same_bytes(tmp_path / "report" / name, study / "report" / name)


if __name__ == "__main__":  # write the expected files of the byte-for-byte test again
    import tempfile

    with tempfile.TemporaryDirectory() as scratch:
        fixture_study(Path(scratch) / "runs")
        write_fixture_report(Path(scratch) / "runs", Path(scratch) / "out")
        EXPECTED.mkdir(parents=True, exist_ok=True)
        for name in REPORT_FILES:
            (EXPECTED / name).write_bytes((Path(scratch) / "out" / name).read_bytes())
    print(f"wrote {', '.join(REPORT_FILES)} to {EXPECTED}", file=sys.stderr)

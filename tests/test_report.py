"""Reports: the paper's table statistics from run folders, and the figures."""

from __future__ import annotations

import csv

import pytest

from hyperrl.report import format_markdown, load_runs, main, results_table


def write_run(folder, agent, seed, returns, evals, warmup=2):
    folder.mkdir(parents=True)
    (folder / "config.yaml").write_text(
        f"env: {{name: gyre_param}}\nagent: {{name: {agent}}}\nprotocol: {{name: quick, warmup_episodes: {warmup}}}\n"
        f"seed: {seed}\n"
    )
    with open(folder / "metrics.csv", "w", newline="") as fh:
        writer = csv.writer(fh)
        writer.writerow(["episode", "return", "eval_return_mean"])
        for i, r in enumerate(returns, start=1):
            writer.writerow([i, r, evals.get(i, "")])


def test_table_is_mean_and_std_over_seeds_of_warmup_free_averages(tmp_path):
    # seed 0: training episodes 3..4 average -2, evals average -1; seed 1: -4 and -3
    write_run(tmp_path / "a0", "hyperl", 0, [-100, -100, -1, -3], {2: -2.0, 4: 0.0})
    write_run(tmp_path / "a1", "hyperl", 1, [-100, -100, -5, -3], {2: -4.0, 4: -2.0})
    write_run(tmp_path / "b0", "td3", 0, [-100, -100, -10, -10], {4: -10.0})
    runs = load_runs([tmp_path])
    assert len(runs) == 3
    table = {row["agent"]: row for row in results_table(runs)}
    assert table["hyperl"]["seeds"] == 2
    assert table["hyperl"]["train_mean"] == pytest.approx(-3.0)
    assert table["hyperl"]["train_std"] == pytest.approx(1.0)
    assert table["hyperl"]["eval_mean"] == pytest.approx(-2.0)
    assert table["hyperl"]["eval_std"] == pytest.approx(1.0)
    assert table["td3"]["train_mean"] == pytest.approx(-10.0)
    md = format_markdown(results_table(runs))
    assert md.index("hyperl") < md.index("td3")  # paper order
    assert "**-3.00 ± 1.00**" in md


def test_cli_writes_tables_and_figures(tmp_path):
    write_run(tmp_path / "runs" / "a0", "hyperl", 0, [-5, -4, -3, -2, -1], {5: -1.0})
    assert main([str(tmp_path / "runs"), "--out", str(tmp_path / "out"), "--smooth", "2"]) == 0
    assert (tmp_path / "out" / "results.md").exists()
    assert (tmp_path / "out" / "gyre_param_rewards.png").stat().st_size > 1000


def test_cli_fails_clearly_without_runs(tmp_path):
    with pytest.raises(SystemExit) as err:
        main([str(tmp_path)])
    assert err.value.code == 2

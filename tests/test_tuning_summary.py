"""docs/results/cpu-quick/tuning/summarize.py: the selection on the tuning seeds and the tuned-against-untuned rows."""

from __future__ import annotations

import functools
import importlib.util
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest
from smoke_config import ROOT

pytest.importorskip("rliable")

_spec = importlib.util.spec_from_file_location("tuning_summary", ROOT / "docs/results/cpu-quick/tuning/summarize.py")
summary = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(summary)


def grid_row(env: str, agent: str, setting: str, iqm: float, seeds: int = 3) -> dict:
    return {"env": env, "agent": agent, "setting": setting, "seeds": seeds, "iqm": iqm}


def full_grid(env: str, agent: str, best: str) -> list[dict]:
    settings = summary.GRID[summary.FAMILY[agent]]
    return [grid_row(env, agent, s, -10.0 if s == best else -50.0 - i) for i, s in enumerate(settings)]


def test_selection_waits_for_every_setting_and_seed_then_takes_the_best_iqm() -> None:
    rows = full_grid("gyre_param", "td3", "lr1e-3_w400-300")
    rows[0]["seeds"] = 2  # one tuning seed of one setting still running
    (pending,) = summary.selection(rows)
    assert pending["chosen"] == "pending" and pending["settings_done"] == "5/6"
    rows[0]["seeds"] = 3
    (chosen,) = summary.selection(rows)
    assert chosen["chosen"] == "lr1e-3_w400-300" and chosen["chosen_iqm"] == -10.0
    assert chosen["committed_runs_serve"] is False
    assert summary.eval_commands([chosen]) == [
        "python train.py +study=tuning env=gyre_param agent=td3 tune_lr=lr1e-3 tune_width=w400-300 seed=0,1,2,3,4"
    ]


def test_an_agent_whose_own_setting_wins_needs_no_new_runs() -> None:
    (chosen,) = summary.selection(full_grid("ks_param", "hyperl", "lr-own_w-own"))
    assert chosen["committed_runs_serve"] is True
    assert summary.eval_commands([chosen]) == []


def test_comparison_rows_pair_untuned_with_untuned_and_tuned_with_tuned(monkeypatch: pytest.MonkeyPatch) -> None:
    # Tuning lifts td3 above hyperl: P(hyperl > td3) goes from 1 (untuned) to 0 (tuned).
    scores = {
        ("hyperl", "lr-own_w-own"): np.array([-10.0, -11, -12, -13, -14]),
        ("hyperl_sac", "lr-own_w-own"): np.array([-20.0, -21, -22, -23, -24]),
        ("td3", "lr3e-4_w-own"): np.array([-30.0, -31, -32, -33, -34]),
        ("td3", "lr1e-3_w400-300"): np.array([-1.0, -2, -3, -4, -5]),
        ("sac", "lr3e-4_w-own"): np.array([-40.0, -41, -42, -43, -44]),
    }
    monkeypatch.setattr(summary, "evaluation_scores", lambda env, agent, setting, own, runs: scores[(agent, setting)])
    # 200 bootstrap samples instead of 2,000: the point estimates asserted below do not depend on them (a minute less)
    for name in ("iqm_with_interval", "probability_of_improvement"):
        monkeypatch.setattr(summary, name, functools.partial(getattr(summary, name), reps=200))
    chosen = [
        {"env": "gyre_param", "agent": a, "chosen": c, "own_setting": summary.OWN_SETTING[summary.FAMILY[a]]}
        for a, c in [("hyperl", "lr-own_w-own"), ("hyperl_sac", "lr-own_w-own"), ("td3", "lr1e-3_w400-300")]
        + [("sac", "lr3e-4_w-own")]
    ]
    peers = {"gyre_param": {"SB3 TD3": np.array([-15.0, -16, -17])}}
    rows = {r["agent"]: r for r in summary.comparison_rows(chosen, Path("unused"), peers)}
    assert list(rows) == ["hyperl", "td3", "sac", "hyperl_sac", "SB3 TD3"]
    td3 = rows["td3"]
    assert (td3["p_hyperl_untuned"], td3["p_hyperl_tuned"]) == (1.0, 0.0)
    assert td3["tuned_iqm"] == pytest.approx(-3.0) and td3["untuned_iqm"] == pytest.approx(-32.0)
    assert math.isnan(rows["hyperl"]["p_hyperl_tuned"]) and rows["hyperl"]["p_hyperl_sac_tuned"] == 0.0
    assert rows["SB3 TD3"]["p_hyperl_tuned"] == 1.0 and rows["SB3 TD3"]["p_hyperl_sac_tuned"] == 0.0
    markdown = summary.comparison_markdown(list(rows.values()), chosen, [])
    assert "| td3 | lr3e-4_w-own | -32.0 [" in markdown and "| SB3 TD3 | — | — | as named | -16.0 [" in markdown


def test_a_task_with_a_pending_agent_or_missing_seeds_gets_no_table(monkeypatch: pytest.MonkeyPatch) -> None:
    chosen = [
        {"env": "ks_param", "agent": a, "chosen": "pending" if a == "sac" else own, "own_setting": own}
        for a, own in ((a, summary.OWN_SETTING[f]) for a, f in summary.FAMILY.items())
    ]
    monkeypatch.setattr(summary, "evaluation_scores", lambda *args: np.array([-1.0, -2, -3, -4, -5]))
    assert summary.comparison_rows(chosen, Path("unused"), {}) == []
    chosen[3]["chosen"] = chosen[3]["own_setting"]
    monkeypatch.setattr(summary, "evaluation_scores", lambda *args: None)  # seeds 0-4 not all finished
    assert summary.comparison_rows(chosen, Path("unused"), {}) == []
    markdown = summary.comparison_markdown([], chosen, [grid_row("ks_param", "td3", "lr1e-4_w-own", -1.0)])
    assert "## ks_param: pending" in markdown and "3 of the grid's 60 runs are finished." in markdown
    markdown = summary.comparison_markdown([], chosen, [], {"ks_param": (7, 10)})
    assert "7 of the 10 evaluation runs of its changed settings are finished." in markdown


def test_evaluation_progress_counts_the_finished_seeds_of_changed_settings_only(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    own = {a: summary.OWN_SETTING[f] for a, f in summary.FAMILY.items()}
    chosen = [{"env": "ks_param", "agent": a, "chosen": own[a], "own_setting": own[a]} for a in own]
    chosen[2]["chosen"] = "lr1e-3_w400-300"  # td3 changed: seeds 0-4 are needed, the others' committed runs serve
    (tmp_path / "ks_param/td3/lr1e-3_w400-300").mkdir(parents=True)
    runs = [SimpleNamespace(finished=s != 2, seed=s) for s in (0, 1, 2, 100)]  # seed 2 running; 100 a tuning seed
    monkeypatch.setattr(summary, "load_runs", lambda roots: runs)
    assert summary.evaluation_progress(chosen, tmp_path) == {"ks_param": (2, 5)}


def test_sb3_rows_keep_full_budget_configurations_with_every_evaluation_seed(tmp_path: Path) -> None:
    episodes, max_steps = summary.committed_budget("gyre_param")
    path = tmp_path / "sb3_peer.csv"
    lines = ["env,agent,seed,final_eval_return,total_episodes,max_steps"]
    lines += [f"gyre_param,SB3 TD3,{s},{-s},{episodes},{max_steps}" for s in summary.EVAL_SEEDS]
    lines += [f"gyre_param,SB3 SAC,{s},{-s},{episodes},{max_steps}" for s in summary.EVAL_SEEDS[:4]]  # seed 4 missing
    lines += [f"gyre_param,SB3 smoke,{s},{-s},{episodes},{max_steps // 10}" for s in summary.EVAL_SEEDS]
    path.write_text("\n".join(lines) + "\n")
    peers = summary.sb3_rows(path)
    assert list(peers["gyre_param"]) == ["SB3 TD3"]
    np.testing.assert_array_equal(peers["gyre_param"]["SB3 TD3"], [0.0, -1, -2, -3, -4])


def test_an_edge_setting_is_set_beside_the_grid_winner_and_evaluated_only_where_it_beats_it(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    own = {a: summary.OWN_SETTING[f] for a, f in summary.FAMILY.items()}
    chosen = [{"env": "ks_param", "agent": a, "chosen": own[a], "chosen_iqm": -100.0} for a in own]
    edge_grid = [
        {**grid_row("ks_param", "td3", "lr3e-3_w-own", -50.0), "final_returns": "-40 -50 -60", "low": -60, "high": -40},
        {
            **grid_row("ks_param", "sac", "lr3e-3_w-own", -500.0),
            "final_returns": "-400 -500 -600",
            "low": -600,
            "high": -400,
        },
        {**grid_row("ks_param", "sac", "lr3e-3_w400-300", -1.0, seeds=2), "final_returns": "-1 -1"},  # running
    ]
    scores = {
        "hyperl": np.array([-10.0, -11, -12, -13, -14]),
        "hyperl_sac": np.array([-60.0, -61, -62, -63, -64]),
        "td3": np.array([-30.0, -31, -32, -33, -34]),  # seeds 0-4 of td3 at 3e-3
        "sac": np.array([-1.0, -1, -1, -1, -1]),  # unused: its edge setting loses to its winner, so no seeds 0-4 row
    }
    monkeypatch.setattr(summary, "evaluation_scores", lambda env, agent, setting, own, runs: scores[agent])
    td3, sac = summary.edge_rows(edge_grid, chosen, Path("runs"), Path("edge"))
    assert td3["beats_winner"] and td3["eval_iqm"] == pytest.approx(-32.0)
    assert (td3["p_hyperl_eval"], td3["p_hyperl_sac_eval"]) == (1.0, 0.0)
    assert not sac["beats_winner"] and "eval_iqm" not in sac
    assert summary.edge_commands([td3, sac], Path("edge")) == [
        "python train.py +study=tuning env=ks_param agent=td3 tune_lr=lr3e-3 tune_width=w-own seed=0,1,2,3,4 "
        "hydra.sweep.dir=edge"
    ]
    markdown = summary.edge_markdown([td3, sac])
    assert (
        "| td3 | lr3e-3_w-own | -40 -50 -60 | -50.0 [-60.0, -40.0] | lr3e-4_w-own | -100.0 | yes | -32.0 [" in markdown
    )
    assert (
        "| ks_param | sac | lr3e-3_w-own | -400 -500 -600 | -500.0 [-600.0, -400.0] | lr3e-4_w-own | -100.0 | no "
        "| — | — | — |" in markdown
    )

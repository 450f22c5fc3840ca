"""What a committed run promises on this machine: its policy file reproduces its final evaluation.

Bit for bit where the run was made on the same kind of machine (:func:`hyperrl.common.machine.same_float_kind` of its
``summary.json``), within a stated tolerance elsewhere. The committed runs were made on an Intel Xeon with
AVX-512; float32 GEMMs sum in another order with other SIMD kernels (AVX2 on an AMD EPYC, or
``MKL_ENABLE_INSTRUCTIONS=AVX2`` on an Intel CPU), and a gyre episode of 800 steps that ends on reaching the
goal, or a chaotic KS trajectory, turns a last-bit difference in an action into another trajectory.
Re-evaluated on an AMD EPYC (AVX2), the 100-episode means of the 90 committed runs with a policy file moved
by 1.9e-5 (median), 0.30 % (90th percentile) and 1.46 % at most (ks_param/hyperl/seed4); their standard
deviations by 3.0 % at most. The tolerance is twice the largest: 3 % on the mean, 6 % on the standard
deviation, still below the gaps the report ranks agents by (hyperl and td3 differ by 40 % on gyre_param).
docs/reproducibility.md lists what each artifact promises.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest
from smoke_config import ROOT

from hyperrl.common.machine import machine_record, same_float_kind
from hyperrl.evaluation.rollouts import evaluate_run

RUNS = ROOT / "docs/results/cpu-quick/runs"
# Both systems and agent families, with the largest difference measured across CPUs (ks_param/hyperl/seed4).
COMMITTED = ["gyre_param/td3/seed0", "gyre_param/hyperl/seed0", "ks_param/hyperl/seed4", "gyre/td3/seed0"]
EVERY_COMMITTED = sorted(str(p.parent.relative_to(RUNS)) for p in RUNS.glob("*/*/seed*/actor.pt"))
MEAN_RTOL, STD_RTOL = 0.03, 0.06
SAME_MACHINE_RTOL = 1e-5  # summary.json holds the float32 mean, evaluate_run a float64 one of the same returns


def recorded(run: str) -> dict:
    """The final evaluation of ``run`` as its ``summary.json`` recorded it, and the machine it ran on."""
    summary = json.loads((RUNS / run / "summary.json").read_text())
    final = summary["evaluations"][-1]
    return {"mean": final["eval_return_mean"], "std": final["eval_return_std"], "machine": summary.get("machine")}


def assert_reproduced(run: str, mean: float, std: float, machine: dict) -> None:
    expected = recorded(run)
    if same_float_kind(expected["machine"], machine):
        assert mean == pytest.approx(expected["mean"], rel=SAME_MACHINE_RTOL), run
        return
    assert mean == pytest.approx(expected["mean"], rel=MEAN_RTOL), run
    assert std == pytest.approx(expected["std"], rel=STD_RTOL), run


@pytest.mark.parametrize("run", COMMITTED)
def test_a_committed_run_is_reproduced_by_its_policy_file(run):
    result = evaluate_run(RUNS / run)
    assert_reproduced(run, result["return_mean"], result["return_std"], machine_record())


@pytest.mark.slow
@pytest.mark.parametrize("run", EVERY_COMMITTED)
def test_every_committed_run_is_reproduced_by_its_policy_file(run):
    result = evaluate_run(RUNS / run)
    assert_reproduced(run, result["return_mean"], result["return_std"], machine_record())


def test_the_tolerance_holds_with_avx2_kernels():
    """The same check in a process whose MKL takes its AVX2 GEMMs: the kernels of an AVX2-only CPU.

    On an Intel CPU with AVX-512 this is the cross-machine case on one machine (the gyre_param/td3/seed0 mean
    moves by 0.009 % on an AMX Xeon); on an AVX2-only CPU the variable changes nothing and the check repeats.
    """
    script = (
        "import json, sys, torch; torch.set_num_threads(1); from hyperrl.evaluation import evaluate_run; "
        "from hyperrl.common.machine import machine_record; "
        "out = {r: evaluate_run(sys.argv[1] + '/' + r) for r in sys.argv[2:]}; "
        "print(json.dumps({'machine': machine_record(), "
        "'runs': {r: [v['return_mean'], v['return_std']] for r, v in out.items()}}))"
    )
    env = {**os.environ, "MKL_ENABLE_INSTRUCTIONS": "AVX2", "OMP_NUM_THREADS": "1"}
    done = subprocess.run(
        [sys.executable, "-c", script, str(RUNS), *COMMITTED], env=env, capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 0, done.stderr
    measured = json.loads(done.stdout.strip().splitlines()[-1])
    assert measured["machine"]["kernel_env"] == {"MKL_ENABLE_INSTRUCTIONS": "AVX2"}
    for run, (mean, std) in measured["runs"].items():
        assert_reproduced(run, mean, std, measured["machine"])


def test_a_run_records_the_machine_that_tells_whether_bits_are_owed():
    machine = machine_record()
    assert machine["cpu_capability"] and machine["torch"] and machine["torch_threads"] >= 1
    assert same_float_kind(machine, dict(machine))
    assert not same_float_kind(machine, machine | {"kernel_env": {"MKL_ENABLE_INSTRUCTIONS": "AVX2"}})
    assert not same_float_kind(machine, machine | {"torch_threads": machine["torch_threads"] + 1})
    # An AMD and an Intel CPU can report the same flags and kernel choice and still differ in float32's last bits.
    assert not same_float_kind(machine, machine | {"cpu_vendor": "SomeOtherVendor"})
    assert same_float_kind(machine, {k: v for k, v in machine.items() if k != "cpu_vendor"})  # an older record
    assert not same_float_kind(None, machine)  # a run made before runs recorded their machine owes no bits

"""Speed work changes no number: env rollouts and smoke runs reproduce those recorded before it.

The KS/gyre envs and ``ParametricEnv`` were sped up while a study was running, so every
committed run must stay reproducible from its config. Recorded before the first speed edit, in
``tests/data/speed_identity.json``:

- SHA-256 digests of every tensor of 200-step rollouts of ``KSEnv`` (``ks_param`` ranges) and
  ``GyreEnv`` (``gyre_param`` ranges) at batch 1 and 256, random actions from a fixed generator and
  episodes short enough (60 steps) that partial resets (with the KS burn-in) happen inside them;
- the ``metrics.csv`` rows (without ``seconds``) of ``protocol=smoke`` runs of td3 and hyperl on the
  gyre and hyperl on ``ks_param``.

Exact floats depend on the CPU kernels (FFT, matmul), so the checks run only on the platform that
recorded them. ``python tests/test_speed_identity.py --record`` rewrites the file (only do that with
the code the study runs).
"""

from __future__ import annotations

import csv
import hashlib
import json
import math
import sys
from pathlib import Path

import pytest
import torch
from tensordict import TensorDictBase

sys.path.insert(0, str(Path(__file__).parent))

from smoke_config import make_cfg, reference_platform, skip_unless_recorded_here  # noqa: E402

from hyperrl.envs import GyreEnv, KSEnv  # noqa: E402
from hyperrl.envs.base import ParametricEnv  # noqa: E402
from hyperrl.training.train import train  # noqa: E402

REFERENCE = Path(__file__).parent / "data" / "speed_identity.json"
ROLLOUT_STEPS = 200
EPISODE_STEPS = 60
BATCHES = (1, 256)
SMOKE_RUNS = {"td3_gyre": ["agent=td3"], "hyperl_gyre": ["agent=hyperl"], "hyperl_ks": ["agent=hyperl", "env=ks_param"]}


def make_env(system: str, batch: int) -> ParametricEnv:
    if system == "ks":
        return KSEnv(nu_range=(-0.25, 0.25), batch_size=[batch], seed=3, max_steps=EPISODE_STEPS, burn_in=20.0)
    return GyreEnv(
        A_range=(0.1, 0.4),
        omega_range=(2 * math.pi / 10, 2 * math.pi / 2),
        batch_size=[batch],
        seed=3,
        max_steps=EPISODE_STEPS,
    )


def rollout(system: str, batch: int) -> TensorDictBase:
    """A rollout with auto partial resets and uniform random actions from a fixed generator."""
    env = make_env(system, batch)
    gen = torch.Generator().manual_seed(11)

    def policy(td: TensorDictBase) -> TensorDictBase:
        td["action"] = torch.rand(env.action_spec.shape, generator=gen) * 2 - 1
        return td

    with torch.no_grad():
        return env.rollout(ROLLOUT_STEPS, policy, break_when_any_done=False)


def digests(td: TensorDictBase) -> dict[str, str]:
    out = {}
    for key, value in sorted(td.items(include_nested=True, leaves_only=True), key=lambda kv: str(kv[0])):
        out[str(key)] = hashlib.sha256(value.contiguous().numpy().tobytes()).hexdigest()
    return out


def smoke_metrics(overrides: list[str], run_dir: Path) -> list[dict[str, str]]:
    # The study's collection mode: the recorded metrics are the committed runs' code path.
    train(make_cfg("collector.reset_at_each_iter=true", *overrides), run_dir)
    with open(run_dir / "metrics.csv", newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


def _reference() -> dict:
    reference = json.loads(REFERENCE.read_text())
    skip_unless_recorded_here(reference["platform"])
    return reference


@pytest.mark.parametrize("batch", BATCHES)
@pytest.mark.parametrize("system", ["ks", "gyre"])
def test_env_rollouts_are_bit_identical_to_the_recorded_ones(system, batch):
    reference = _reference()
    td = rollout(system, batch)
    assert bool(td["next", "done"].any()), "the rollout should cross episode ends (partial resets)"
    assert digests(td) == reference["rollouts"][f"{system}_{batch}"]


@pytest.mark.parametrize("name", sorted(SMOKE_RUNS))
def test_smoke_runs_reproduce_the_recorded_metrics(tmp_path, name):
    reference = _reference()
    assert smoke_metrics(SMOKE_RUNS[name], tmp_path) == reference["smoke_metrics"][name]


def record() -> None:
    import tempfile

    torch.set_flush_denormal(True)
    torch.set_num_threads(1)
    data = {
        "_about": "tests/test_speed_identity.py: recorded with the code the study runs (before the speed work)",
        "platform": reference_platform(),
        "rollouts": {f"{s}_{b}": digests(rollout(s, b)) for s in ("ks", "gyre") for b in BATCHES},
        "smoke_metrics": {},
    }
    for name, overrides in SMOKE_RUNS.items():
        with tempfile.TemporaryDirectory() as tmp:
            data["smoke_metrics"][name] = smoke_metrics(overrides, Path(tmp))
    REFERENCE.write_text(json.dumps(data, indent=1) + "\n")


if __name__ == "__main__":
    if sys.argv[1:] != ["--record"]:
        sys.exit("usage: python tests/test_speed_identity.py --record")
    record()

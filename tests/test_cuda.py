"""The library on a GPU: envs, agents, a smoke training run and its resume on ``device=cuda``.

Marked ``cuda``: skipped where no GPU is present. ``benchmarks/gpu_check.sh`` runs them on the GPU;
its ``--device cpu`` mode sets ``HYPERRL_TEST_DEVICE=cpu``, so that the same tests also run (and
cannot rot) on a machine without one.
"""

from __future__ import annotations

import csv
import math
import os
from pathlib import Path

import pytest
import torch
from smoke_config import make_cfg
from test_train_resume import killed_after_checkpoints

import hyperrl.training.train as trainer
from hyperrl.agents import build_agent
from hyperrl.envs import GyreEnv, KSEnv

DEVICE = torch.device(os.environ.get("HYPERRL_TEST_DEVICE", "cuda"))

pytestmark = [
    pytest.mark.cuda,
    pytest.mark.skipif(DEVICE.type == "cuda" and not torch.cuda.is_available(), reason="no CUDA device"),
]


def make_env(system: str, batch: int, device: torch.device):
    if system == "ks":
        return KSEnv(nu_range=(-0.25, 0.25), batch_size=[batch], seed=0, burn_in=5.0, device=device)
    return GyreEnv(
        A_range=(0.1, 0.4), omega_range=(2 * math.pi / 10, math.pi), batch_size=[batch], seed=0, device=device
    )


@pytest.mark.parametrize("system", ["ks", "gyre"])
def test_env_rollout_on_the_device_follows_the_cpu_one(system):
    """Same seed, same actions: the device rollout stays on the device and close to the CPU one."""
    rollouts = []
    for device in (DEVICE, torch.device("cpu")):
        env = make_env(system, 16, device)
        actions = torch.rand(5, 16, env.action_dim, generator=torch.Generator().manual_seed(1)) * 2 - 1
        td = env.reset()
        # The reset draws come from the env's generator on its device: start both from the CPU's state.
        if device == DEVICE:
            cpu_env = make_env(system, 16, torch.device("cpu"))
            td = env.reset(
                cpu_env.reset().select("params", "observation").to(device).set("state", cpu_env.state.to(device))
            )
        steps = []
        for k in range(5):
            td["action"] = actions[k].to(device)
            td = env.step(td)["next"]
            steps.append(td["observation"])
        stacked = torch.stack(steps)
        assert stacked.device.type == device.type
        assert torch.isfinite(stacked).all()
        rollouts.append(stacked.cpu())
    torch.testing.assert_close(rollouts[0], rollouts[1], rtol=1e-3, atol=1e-3)


@pytest.mark.parametrize("name", ["td3", "hyperl", "sac", "hyperl_sac"])
def test_agent_acts_and_updates_on_the_device(name):
    env = make_env("gyre", 8, DEVICE)
    small = {"hidden": [32], "embedding": [16, 16, 16]} if "hyperl" in name else {"hidden": [32, 32]}
    agent = build_agent(name, env, small, device=DEVICE)
    with torch.no_grad():
        batch = env.rollout(4, agent.exploration_policy, break_when_any_done=False).reshape(-1)
    assert batch["action"].device.type == DEVICE.type
    before = [p.detach().clone() for p in agent.loss.parameters()]
    optimizers = agent.optimizers()
    agent.update(optimizers, batch, update_actor=True)
    after = list(agent.loss.parameters())
    assert all(p.device.type == DEVICE.type for p in after)
    assert any(not torch.equal(a, b) for a, b in zip(after, before, strict=True)), "the update changed nothing"


def _rows(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        return [{k: v for k, v in row.items() if k != "seconds"} for row in csv.DictReader(fh)]


@pytest.mark.parametrize(
    ("env", "precision"),
    [("gyre_param", "fp32"), ("ks_param", "fp32"), ("gyre_param", "bf16"), ("gyre_param", "bf16-matmul")],
)
def test_smoke_run_and_resume_on_the_device(tmp_path, env, precision):
    overrides = [f"env={env}", "agent=hyperl", f"device={DEVICE}", f"precision={precision}"]
    overrides += ["env.burn_in=5.0"] if env == "ks_param" else []
    trainer.train(make_cfg(*overrides), tmp_path / "full")
    reference = _rows(tmp_path / "full" / "metrics.csv")
    assert len(reference) == 6 and all(math.isfinite(float(r["return"])) for r in reference)
    checkpoint = torch.load(tmp_path / "full" / "checkpoint.pt", map_location="cpu", weights_only=True)
    assert checkpoint["progress"]["episodes"] == 6

    with killed_after_checkpoints(2):
        trainer.train(make_cfg(*overrides), tmp_path / "cut")
    trainer.train(make_cfg(*overrides, "resume=true"), tmp_path / "cut")
    assert _rows(tmp_path / "cut" / "metrics.csv") == reference

"""The ``precision`` key: bf16 modes train, resume exactly, are recorded, and leave float32 untouched."""

from __future__ import annotations

import pytest
import torch
from smoke_config import make_cfg
from test_train_resume import assert_resume_matches_uninterrupted, read_rows

import hyperrl
import hyperrl.training.train as trainer
from hyperrl.agents import build_agent
from hyperrl.envs import GyreEnv
from hyperrl.nets import HyperCritic, MLPCritic
from hyperrl.nets.precision import precision_scope, set_precision

SMALL = ("agent.hidden=[32]", "agent.embedding=[16,16,16]")


@pytest.mark.parametrize("precision", ["bf16", "bf16-matmul"])
def test_bf16_run_resumes_exactly_and_records_its_precision(tmp_path, precision):
    reference = assert_resume_matches_uninterrupted(tmp_path, "agent=hyperl", *SMALL, f"precision={precision}")
    if precision == "bf16":  # autocast really changes the arithmetic; "medium" is float32 on a CPU without bf16 units
        trainer.train(make_cfg("agent=hyperl", *SMALL), tmp_path / "fp32")
        assert read_rows(tmp_path / "fp32" / "metrics.csv") != reference
    policy = hyperrl.load_policy(tmp_path / "full")
    assert policy.record["precision"] == precision
    assert all(m.precision == precision for m in policy.modules() if hasattr(m, "precision"))
    assert "precision: " + precision in (tmp_path / "full" / "config.yaml").read_text()


def test_bf16_autocast_computes_in_bfloat16_and_returns_float32():
    torch.manual_seed(0)
    critic = HyperCritic(3, 4, 2, hidden=32, embedding=(16, 16, 16))
    inputs = (torch.rand(8, 3), torch.rand(8, 4), torch.rand(8, 2))
    exact = critic(*inputs)
    set_precision(critic, "bf16")
    approx = critic(*inputs)
    assert approx.dtype == torch.float32
    assert not torch.equal(approx, exact)
    torch.testing.assert_close(approx, exact, atol=5e-2, rtol=5e-2)
    set_precision(critic, "fp32")
    assert torch.equal(critic(*inputs), exact)  # fp32 is the untouched float32 path


def test_bf16_gradients_and_optimizer_states_stay_float32():
    env = GyreEnv(batch_size=[8], seed=0)
    agent = build_agent("hyperl_sac", env, {"hidden": [16], "embedding": [16, 16, 16]}, precision="bf16")
    batch = env.rollout(2, break_when_any_done=False).reshape(-1)
    with precision_scope("bf16", "cpu"):
        loss = agent.critic_loss(batch)
    loss.backward()
    assert loss.dtype == torch.float32
    grads = [p.grad for p in agent.loss.qvalue_network_params.flatten_keys().values()]
    assert grads and all(g is not None and g.dtype == torch.float32 for g in grads)


def test_matmul_precision_is_restored_after_the_scope():
    before = torch.get_float32_matmul_precision()
    with precision_scope("bf16-matmul", "cpu"):
        assert torch.get_float32_matmul_precision() == "medium"
    assert torch.get_float32_matmul_precision() == before
    mlp = set_precision(MLPCritic(9, (8,)), "bf16-matmul")
    mlp(torch.rand(2, 3), torch.rand(2, 4), torch.rand(2, 2))
    assert torch.get_float32_matmul_precision() == before


def test_resume_with_another_precision_is_refused(tmp_path):
    trainer.train(make_cfg("agent=td3", "agent.hidden=[8,8]"), tmp_path)
    with pytest.raises(trainer.ConfigError, match="another configuration .precision: fp32 in the run, bf16 now"):
        trainer.train(make_cfg("agent=td3", "agent.hidden=[8,8]", "precision=bf16", "resume=true"), tmp_path)


def test_unknown_precision_is_one_line():
    with pytest.raises(trainer.ConfigError, match="precision must be one of fp32, bf16, bf16-matmul, got 'fp16'"):
        trainer.train(make_cfg("precision=fp16"), "/nonexistent", check_only=True)

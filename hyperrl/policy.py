"""The portable policy file ``actor.pt``: a trained actor's weights and what is needed to rebuild it.

The file needs neither Hydra nor the training checkpoint, and loads on any device::

    policy = hyperrl.load_policy("runs/gyre_param/hyperl/quick/seed0_...")   # the folder or its actor.pt
    td = policy(env.reset())                                                # writes "action"
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule

from hyperrl.agents import AGENTS, AgentConfig, build_actor, build_agent
from hyperrl.envs import make_env
from hyperrl.nets.precision import set_precision

__all__ = ["POLICY_FILE", "POLICY_FORMAT", "policy_record", "save_policy", "load_policy", "read_policy_record"]

POLICY_FILE = "actor.pt"
POLICY_FORMAT = 1  # bump when the record's layout changes; load_policy refuses other versions


def policy_record(
    agent_name: str,
    config: AgentConfig,
    actor: TensorDictModule,
    dims: tuple[int, int, int],
    env_cfg: Mapping[str, Any],
    **extra: Any,
) -> dict[str, Any]:
    """What ``actor.pt`` holds: weights on the CPU, the agent and env configs, and ``extra`` (seed, episode).

    ``actor`` is the agent's deterministic actor (``Agent.actor``; for SAC the ``DeterministicPolicy``, whose
    weights are those of the ``TanhNormal`` policy it wraps). Fields added to ``AgentConfig`` since a file was
    written take their defaults on loading, so older files keep loading under the same ``POLICY_FORMAT``.
    """
    return {
        "format": POLICY_FORMAT,
        "agent": agent_name,
        "agent_config": asdict(config),
        "dims": {"observation": dims[0], "params": dims[1], "action": dims[2]},
        "env": dict(env_cfg),
        "state_dict": {k: v.detach().cpu() for k, v in actor.state_dict().items()},
        **extra,
    }


def save_policy(record: Mapping[str, Any], path: str | Path) -> None:
    """Write ``record`` atomically (temporary file, fsync, rename)."""
    path = Path(path)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as fh:
        torch.save(dict(record), fh)
        fh.flush()
        os.fsync(fh.fileno())
    os.replace(tmp, path)


def _from_checkpoint(checkpoint_path: Path) -> dict[str, Any]:
    """The policy record of a run folder that predates ``actor.pt``: rebuild the agent, load its loss state."""
    checkpoint = torch.load(checkpoint_path, map_location="cpu", weights_only=False)
    config = checkpoint["config"]
    agent_cfg = dict(config["agent"])
    name = agent_cfg.pop("name")
    env = make_env(config["env"], batch_size=1, seed=0)
    agent = build_agent(name, env, agent_cfg, device="cpu", precision=config.get("precision", "fp32"))
    agent.loss.load_state_dict(checkpoint["loss"])
    dims = (env.obs_dim, env.params_dim, env.action_dim)
    return policy_record(
        name,
        agent.config,
        agent.actor,
        dims,
        config["env"],
        seed=config.get("seed"),
        episodes=checkpoint["progress"]["episodes"],
        precision=config.get("precision", "fp32"),
    )


def read_policy_record(path: str | Path) -> dict[str, Any]:
    """The record of ``path``: an ``actor.pt``, or a run folder holding one (or only ``checkpoint.pt``)."""
    path = Path(path)
    if path.is_dir():
        if (path / POLICY_FILE).exists():
            path = path / POLICY_FILE
        elif (path / "checkpoint.pt").exists():
            return _from_checkpoint(path / "checkpoint.pt")
        else:
            raise FileNotFoundError(f"{path} holds no {POLICY_FILE} and no checkpoint.pt")
    if not path.exists():
        raise FileNotFoundError(f"no policy file at {path}")
    try:
        record = torch.load(path, map_location="cpu", weights_only=False)
    except Exception as err:  # a truncated or foreign file
        raise ValueError(f"{path} is not a readable policy file ({type(err).__name__}: {err})") from None
    if not isinstance(record, dict) or record.get("format") != POLICY_FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise ValueError(f"{path} has policy format {found!r}; this version of hyperrl reads {POLICY_FORMAT}")
    return record


def load_policy(path: str | Path, device: torch.device | str = "cpu") -> TensorDictModule:
    """The deterministic actor stored at ``path`` (an ``actor.pt`` or its run folder), in eval mode.

    It reads ``observation`` and ``params`` (``observation`` only for ``td3_nomu``) and writes ``action``.
    For a SAC agent it is a :class:`~hyperrl.nets.DeterministicPolicy`: it acts by ``tanh(loc)``, the
    ``TanhNormal``'s deterministic sample, under any exploration type, exactly as the run's evaluations
    did (it also writes ``loc`` and ``scale``; ``policy.stochastic_actor`` is the sampling policy).
    The module carries its record's metadata as ``policy.record`` (agent, env config, seed, ...; no weights).

    Example:
        >>> import tempfile, torch
        >>> from hyperrl.agents import AGENTS, build_actor
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[3], seed=0)
        >>> actor = build_actor(AGENTS["td3"], env.obs_dim, env.params_dim, env.action_dim)
        >>> folder = tempfile.mkdtemp()
        >>> save_policy(policy_record("td3", AGENTS["td3"], actor, (3, 4, 2), {"system": "gyre"}), folder + "/actor.pt")
        >>> load_policy(folder)(env.reset())["action"].shape
        torch.Size([3, 2])
    """
    record = read_policy_record(path)
    name = record["agent"]
    if name not in AGENTS:
        raise ValueError(f"{path}: unknown agent {name!r}; this version of hyperrl knows {sorted(AGENTS)}")
    config = AgentConfig.from_mapping(AGENTS[name], record["agent_config"])
    dims = record["dims"]
    actor = build_actor(config, dims["observation"], dims["params"], dims["action"])
    actor.load_state_dict(record["state_dict"])
    set_precision(actor, record.get("precision", "fp32"))  # files written before the key ran in float32
    actor = actor.to(device).eval()
    actor.record = {k: v for k, v in record.items() if k != "state_dict"}
    return actor

"""The portable policy file ``actor.pt``: a trained actor's weights and what is needed to rebuild it.

The file needs neither Hydra nor the training checkpoint, and loads on any device::

    policy = hyperrl.load_policy("runs/gyre_param/hyperl/quick/seed0_...")   # the folder or its actor.pt
    td = policy(env.reset())                                                # writes "action"
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path
from typing import Any

import torch
from tensordict.nn import TensorDictModule

from hyperrl.agents.base import build_actor, build_agent
from hyperrl.agents.config import AGENTS, AgentConfig
from hyperrl.common.files import load_plain, save_atomically
from hyperrl.common.run_folder import CHECKPOINT_FILE, POLICY_FILE
from hyperrl.envs import make_env
from hyperrl.nets.precision import set_precision

__all__ = [
    "POLICY_FORMAT",
    "CHECKPOINT_VERSION",
    "CHECKPOINT_KEYS",
    "policy_record",
    "save_policy",
    "load_policy",
    "read_policy_record",
    "read_checkpoint",
    "warm_start",
]

POLICY_FORMAT = 1  # bump when the record's layout changes; load_policy refuses other versions
# The format of what the trainer writes to checkpoint.pt, stored in it as "version". Bump it with any change that
# an older trainer could not resume from. A checkpoint without the key predates the key: the format is 1.
CHECKPOINT_VERSION = 1
CHECKPOINT_KEYS = ("config", "loss", "optimizers", "buffer", "rng", "progress")
_REMEDY = "restore a good copy, or remove the file to start the run over"


def read_checkpoint(path: str | Path, map_location: torch.device | str = "cpu") -> dict[str, Any]:
    """Read a run's ``checkpoint.pt`` (:func:`load_plain`), refusing a damaged one or one of another format.

    Raises a one-line ``ValueError`` that names the file, why, and what to do. Only reads.
    """
    path = Path(path)
    try:
        checkpoint = load_plain(path, "a checkpoint written by hyperrl.training", map_location)
    except ValueError as err:
        raise ValueError(f"{err}: {_REMEDY}") from None
    if not isinstance(checkpoint, dict) or not set(CHECKPOINT_KEYS) <= set(checkpoint):
        raise ValueError(f"{path} is not a checkpoint written by hyperrl.training: {_REMEDY}")
    version = checkpoint.get("version", 1)
    if version != CHECKPOINT_VERSION:
        raise ValueError(
            f"{path} is in checkpoint format {version!r}, this trainer reads format {CHECKPOINT_VERSION}: resume it "
            "with the hyperrl version that wrote it, or remove the file to start the run over"
        )
    return checkpoint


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
    """Write ``record`` atomically (temporary file, fsync, rename); a failing write raises ``OSError`` naming ``path``.

    The previous file stays as it was, and no temporary file is left.
    """
    save_atomically(dict(record), Path(path))


def _from_checkpoint(checkpoint_path: Path) -> dict[str, Any]:
    """The policy record of a run folder that predates ``actor.pt``: rebuild the agent, load its loss state."""
    checkpoint = read_checkpoint(checkpoint_path)  # the checks resume applies: plain values, format version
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
        elif (path / CHECKPOINT_FILE).exists():
            return _from_checkpoint(path / CHECKPOINT_FILE)
        else:
            raise FileNotFoundError(f"{path} holds no {POLICY_FILE} and no {CHECKPOINT_FILE}")
    if not path.exists():
        raise FileNotFoundError(f"no policy file at {path}")
    record = load_plain(path, "a hyperrl policy file")
    if not isinstance(record, dict) or record.get("format") != POLICY_FORMAT:
        found = record.get("format") if isinstance(record, dict) else type(record).__name__
        raise ValueError(f"{path} has policy format {found!r}; this version of hyperrl reads {POLICY_FORMAT}")
    missing = {"agent", "agent_config", "dims", "env", "state_dict"} - set(record)
    if missing:
        raise ValueError(f"{path} is not a hyperrl policy file: it lacks {sorted(missing)}")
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


def warm_start(agent: Any, path: str | Path) -> dict[str, Any]:
    """Start ``agent``'s actor from the policy at ``path`` (an ``actor.pt`` or its run folder): fine-tuning.

    The file's weights must fit the actor name for name and shape for shape: the same architecture, widths and
    dims (``dagger`` fits ``shac`` and ``td3``, ``hyperl_dagger`` fits ``hyperl_shac`` and ``hyperl``). A target
    actor (TD3's) starts from the same weights. The critics start fresh. Raises ``ValueError`` naming the first
    name or shape that does not fit; returns the file's metadata (agent, seed, episodes; no weights).

    Example:
        >>> import tempfile
        >>> from hyperrl.agents.shac import build_shac_agent
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[2], seed=0)
        >>> teacher = build_actor(AGENTS["dagger"], env.obs_dim, env.params_dim, env.action_dim)
        >>> folder = tempfile.mkdtemp()
        >>> save_policy(policy_record("dagger", AGENTS["dagger"], teacher, (3, 4, 2), {}), folder + "/actor.pt")
        >>> student = build_shac_agent("shac", env)
        >>> warm_start(student, folder)["agent"]
        'dagger'
        >>> torch.equal(student.actor.state_dict()["module.net.0.weight"], teacher.state_dict()["module.net.0.weight"])
        True
    """
    record = read_policy_record(path)
    weights, own = record["state_dict"], agent.actor.state_dict()
    for name, tensor in own.items():
        if name not in weights:
            raise ValueError(f"{path} holds a {record['agent']} actor without {name}: it does not fit {agent.name}'s")
        if weights[name].shape != tensor.shape:
            raise ValueError(
                f"{path} holds a {record['agent']} actor whose {name} is {tuple(weights[name].shape)}, "
                f"{agent.name}'s is {tuple(tensor.shape)}: start from a policy of the same architecture and dims"
            )
    if extra := sorted(set(weights) - set(own)):
        raise ValueError(f"{path} holds a {record['agent']} actor with {extra[0]}, which {agent.name}'s lacks")
    agent.actor.load_state_dict(weights)  # in place: the loss module's actor parameters are the module's own
    target = getattr(agent.loss, "target_actor_network_params", None)
    if target is not None:  # TD3's delayed actor; SHAC's "target" actor is the actor itself
        target.data.copy_(agent.loss.actor_network_params.data)
    return {k: v for k, v in record.items() if k != "state_dict"}

"""The policies' robustness to what they see of mu: each run's return under each source, and its figures.

The measurements behind ``python -m hyperrl.estimation robustness``: every (run, source) pair's episode returns
(:func:`measure`, resumable through the command's ``robustness_returns.jsonl``, :func:`read_returns`), then the
return against the noise level, inside and outside the training range, beside the agent that sees no mu.
"""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path
from typing import Any

import matplotlib.pyplot as plt
import numpy as np
import torch
from omegaconf import OmegaConf
from torchrl.envs import TransformedEnv

from hyperrl.common.errors import ConfigError
from hyperrl.common.files import save_figure
from hyperrl.common.run_folder import CONFIG_FILE, POLICY_FILE
from hyperrl.envs import make_env
from hyperrl.envs.rollouts import rollout_from, rollout_returns
from hyperrl.estimation.sources import EstimatedParams
from hyperrl.estimation.spec import ParamsSpec, make_params_transform

__all__ = [
    "NO_MU_AGENT",
    "RETURNS_FILE",
    "ROBUSTNESS_COLUMNS",
    "measure",
    "read_returns",
    "read_run_config",
    "robustness_figures",
]

ROBUSTNESS_COLUMNS = [
    "env", "agent", "seed", "params_source", "sigma", "return_mean", "return_std", "episodes", "in_training_range",
]  # fmt: skip
# The figures' reference line: the agent that sees no mu, which no source of mu can help or hurt.
NO_MU_AGENT = "td3_nomu"
RETURNS_FILE = "robustness_returns.jsonl"


def read_run_config(run: Path) -> dict[str, Any]:
    path = run / CONFIG_FILE
    try:
        config = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    except FileNotFoundError:
        raise ConfigError(f"{run} holds {POLICY_FILE} but no config.yaml: robustness needs the run's env") from None
    except Exception as err:  # a yaml or interpolation error: OmegaConf raises many kinds
        raise ConfigError(f"{path}: cannot read it ({type(err).__name__}: {err})") from None
    if not (isinstance(config, dict) and isinstance(config.get("env"), dict) and "name" in config["env"]):
        raise ConfigError(f"{path} names no env (env.name): is it a training run's config.yaml?")
    return config


def read_returns(path: Path, settings: dict[str, Any]) -> dict[tuple[str, str], dict[str, Any]]:
    """The (run, source) measurements of ``path`` taken under ``settings`` (the same episodes and estimators).

    ``path`` holds every episode's return, one JSON line per (run, source): the command resumes from it, and a
    later call with more runs measures only those. The line being written when a command was killed is
    dropped (and measured again).
    """
    if not path.exists():
        return {}
    text = path.read_text()
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
        path.write_text(text)
    items = (json.loads(line) for line in text.splitlines())
    return {(item["run"], item["source"]): item for item in items if item.get("settings") == settings}


def measure(env_cfg, policy, spec: ParamsSpec, start, truth, ranges, args) -> dict[str, Any]:
    """``policy``'s return on each episode of ``start`` under ``spec``, and for an estimator its error curve.

    The curve is ``|estimate - true| / width`` per step, over the physical parameters and the episodes still in
    their first episode (after its end, a row runs an episode of another mu).
    """
    env = make_env(env_cfg, batch_size=args.episodes, seed=args.seed, max_steps=args.max_steps)
    transform = make_params_transform(spec, env_cfg, window=args.window, every=args.every, seed=args.seed,
                                      record=True)  # fmt: skip
    if transform is not None:
        env = TransformedEnv(env, transform)
    rollout = rollout_from(env, policy, start)
    stats = rollout_returns(rollout)
    measured: dict[str, Any] = {"returns": stats["return"].double().tolist()}
    if isinstance(transform, EstimatedParams) and transform.history:
        history = torch.stack(transform.history)  # (T, episodes, n_physical)
        error = ((history.double() - truth).abs() / (ranges[:, 1] - ranges[:, 0])).mean(-1)
        alive = (torch.arange(len(error))[:, None] < stats["length"]).double()  # (T, episodes)
        curve = (error * alive).sum(-1) / alive.sum(-1).clamp(min=1)
        measured["estimation_error"] = curve[alive.any(-1)].tolist()
    return measured


def robustness_figures(rows, errors, out: Path, env_name: str) -> None:
    by = defaultdict(list)
    reference = defaultdict(list)
    for _env, agent, _seed, source, sigma, mean, _std, _n, inside in rows:
        if agent == NO_MU_AGENT and source == "true":
            reference[inside].append(float(mean))
        if source == "true" or source.startswith("noisy:"):
            by[(agent, inside, float(sigma))].append(float(mean))
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True, constrained_layout=True)
    for ax, inside in zip(axes, (True, False), strict=True):
        agents = sorted({a for a, i, _ in by if i == inside and a != NO_MU_AGENT})
        for agent in agents:
            sigmas = sorted(s for a, i, s in by if a == agent and i == inside)
            ax.plot(sigmas, [np.mean(by[(agent, inside, s)]) for s in sigmas], marker="o", label=agent)
        if reference[inside]:
            ax.axhline(np.mean(reference[inside]), color="k", linestyle="--", label=f"{NO_MU_AGENT} (no mu)")
        ax.set(xlabel="sigma (fraction of the training range's width)", title=f"mu {'in' if inside else 'out of'} "
               "the training range")  # fmt: skip
    axes[0].set_ylabel("return (mean over episodes and seeds)")
    axes[-1].legend(fontsize=8)
    fig.suptitle(f"{env_name}: return under noisy mu")
    save_figure(fig, out / f"robustness_{env_name}.png")
    fig, ax = plt.subplots(figsize=(6, 4), constrained_layout=True)
    for label, error in errors.items():
        ax.plot(np.arange(1, len(error) + 1), error, label=label)
    ax.set(xlabel="time step", ylabel="|estimate - true| / range width (mean)", title=f"{env_name}: estimation error")
    if errors:
        ax.legend(fontsize=8)
    save_figure(fig, out / f"estimation_error_{env_name}.png")

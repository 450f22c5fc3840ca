"""The checks of ``python -m hyperrl.estimation``'s arguments, before any work: env yamls, counts and margins,
windows that fit an episode, estimators of the env's system, and the output folder (:mod:`hyperrl.common.outputs`).

Each raises :class:`~hyperrl.common.errors.ConfigError` with a one-line message; :mod:`hyperrl.estimation.command`
calls them.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

from omegaconf import OmegaConf

from hyperrl.common.checks import check_seed
from hyperrl.common.errors import ConfigError
from hyperrl.common.outputs import Outputs, check_outputs, input_path
from hyperrl.envs import make_env
from hyperrl.estimation.common import physical_index
from hyperrl.estimation.learned import ESTIMATOR_FILE, LearnedEstimator
from hyperrl.estimation.robustness import RETURNS_FILE

__all__ = [
    "CONF_ENV",
    "OUTPUTS",
    "check_common",
    "check_env",
    "check_estimator",
    "check_out",
    "env_input",
    "episode_steps",
    "finite",
    "load_env_config",
    "positive",
    "window_fits",
    "with_max_steps",
]

CONF_ENV = Path(__file__).resolve().parents[2] / "conf" / "env"
# Every file of the three subcommands, which may share a folder (the unknown-mu study's <env>/).
NAMES = ("estimator.pt", "accuracy_*.csv", "robustness.csv", RETURNS_FILE, "robustness_*.png", "estimation_error_*.png")
OUTPUTS = {
    "fit": Outputs("python -m hyperrl.estimation", NAMES, main=(ESTIMATOR_FILE,), part="fit"),
    "accuracy": Outputs("python -m hyperrl.estimation", NAMES, main=("accuracy_*.csv",), part="accuracy"),
    "robustness": Outputs(
        "python -m hyperrl.estimation", NAMES, ("robustness.csv", RETURNS_FILE), "robustness", in_place=(RETURNS_FILE,)
    ),
}


def load_env_config(name: str) -> dict[str, Any]:
    """``conf/env/<name>.yaml`` or the yaml at ``name``, without its Hydra ``defaults``; checked by building it."""
    path = Path(name) if name.endswith((".yaml", ".yml")) else CONF_ENV / f"{name}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in CONF_ENV.glob("*.yaml"))
        raise ConfigError(f"unknown env {name!r}: no {path}; known envs: {', '.join(known)}")
    try:
        cfg = OmegaConf.to_container(OmegaConf.load(path), resolve=True)
    except Exception as err:  # a yaml or interpolation error: OmegaConf raises many kinds
        raise ConfigError(f"{path}: cannot read it ({type(err).__name__}: {err})") from None
    if not isinstance(cfg, dict):
        raise ConfigError(f"{path}: an env yaml is a mapping of keys, got {type(cfg).__name__}")
    cfg.pop("defaults", None)
    check_env(cfg, str(path))
    return cfg


def check_env(cfg: dict[str, Any], where: str) -> None:
    """The env builds and has physical parameters to estimate, or a :class:`ConfigError` naming ``where``."""
    try:
        physical_index(make_env(cfg, batch_size=1, seed=0))
    except ValueError as err:
        raise ConfigError(f"{where}: {err}") from None


def positive(value: int | None, name: str, least: int = 1) -> None:
    if value is not None and value < least:
        raise ConfigError(f"--{name} must be >= {least}, got {value}")


def finite(value: float, name: str) -> None:
    """A margin or a sigma: a finite number >= 0 (an infinite margin widens the range to all reals)."""
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"--{name} must be a finite number >= 0, got {value:g}")


def episode_steps(env_cfg: dict[str, Any], max_steps: int | None) -> tuple[int, str]:
    """The steps of an episode of ``env_cfg`` under ``--max-steps``, and where that number comes from."""
    if max_steps is not None:
        return int(max_steps), "--max-steps"
    return int(make_env(env_cfg, batch_size=1, seed=0).max_steps), "the env's max_steps"


def window_fits(window: int, env_cfg: dict[str, Any], max_steps: int | None, what: str) -> None:
    # A window is read inside one episode: a longer one is never filled (no estimate, or no training data).
    steps, source = episode_steps(env_cfg, max_steps)
    if window > steps:
        raise ConfigError(
            f"{what}: a window of {window} steps is longer than an episode of "
            f"{env_cfg.get('name', env_cfg.get('system'))} ({steps} steps, {source}); give at most {steps}"
        )


def check_estimator(estimator: LearnedEstimator, path: object, env_cfg: dict[str, Any]) -> None:
    """A learned estimator reads the env's system, its observation layout, and windows that fit an episode."""
    system = env_cfg.get("system")
    if estimator.env_cfg.get("system") != system:
        raise ConfigError(
            f"the estimator {path} is for system {estimator.env_cfg.get('system')!r}, the env is of {system!r}"
        )
    env = make_env(env_cfg, batch_size=1, seed=0)
    if estimator.step_dim != 2 * env.obs_dim + env.action_dim:
        raise ConfigError(
            f"the estimator {path} reads observations of {estimator.env.obs_dim} values and actions of "
            f"{estimator.env.action_dim}; the env has {env.obs_dim} and {env.action_dim}"
        )


def check_out(args, **inputs: Any) -> None:
    """``--out`` of the subcommand: writable, and free of outputs it must not replace (the module's doc)."""
    common = {key: getattr(args, key) for key in ("seed", "max_steps")}
    check_outputs(args.out, OUTPUTS[args.command], {**inputs, **common}, args.overwrite)


def env_input(name: str, out: Path) -> str:
    """``--env`` as an input: a name of ``conf/env/``, or an env yaml's path relative to ``--out``."""
    return input_path(name, out) if name.endswith((".yaml", ".yml")) else name


def check_common(args) -> None:
    positive(args.max_steps, "max-steps")
    positive(args.threads, "threads")
    try:
        check_seed(args.seed, "--seed")
    except ValueError as err:
        raise ConfigError(str(err)) from None


def with_max_steps(env_cfg: dict[str, Any], max_steps: int | None) -> dict[str, Any]:
    # The gyre's observation holds k / max_steps: an estimator must know the episode length its env has.
    return env_cfg if max_steps is None else {**env_cfg, "max_steps": int(max_steps)}

"""Build an env from its configuration mapping (``conf/env/*.yaml``): ``system`` picks the class.

``system`` is a registered short name (a class's :attr:`~hyperrl.envs.ParametricEnv.system_name`: ``ks``,
``gyre``) or, as Hydra's ``_target_``, the dotted import path of any :class:`~hyperrl.envs.ParametricEnv`
subclass (``my_package.envs.MyEnv``), so a user's system needs no change to the library.
"""

from __future__ import annotations

import importlib
import inspect
from collections.abc import Mapping
from typing import Any

import torch

from hyperrl.envs.base import ParametricEnv
from hyperrl.envs.gyre import GyreEnv
from hyperrl.envs.ks import KSEnv

__all__ = [
    "SYSTEMS", "make_env", "resolve_system", "import_object", "system_label", "env_keywords", "TRAINER_SET_ENV_ARGS",
]  # fmt: skip

# The library's own systems, registered under the short names they declare themselves.
SYSTEMS: dict[str, type[ParametricEnv]] = {cls.system_name: cls for cls in (KSEnv, GyreEnv)}  # type: ignore[misc]
# Short names of systems built from their configuration (any gymnasium env, ``system: gym``), by import path:
# imported on first use, and not in SYSTEMS, whose per-system tables (map axes, MPC defaults) they have no entry in.
CONFIGURED_SYSTEMS: dict[str, str] = {"gym": "hyperrl.envs.gym_param.GymParamEnv"}
# Constructor arguments the library sets itself (make_env): not configuration keys.
TRAINER_SET_ENV_ARGS = frozenset({"batch_size", "device", "seed"})


def import_object(path: str) -> Any:
    """The object a dotted import path names (``package.module.Name``), or ``ValueError`` in one line.

    Example:
        >>> import_object("hyperrl.envs.gyre.GyreEnv").__name__
        'GyreEnv'
    """
    module_name, _, attribute = str(path).rpartition(".")
    if not module_name:
        raise ValueError(f"{path!r} is not a dotted import path (package.module.Name)")
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"cannot import {module_name!r} for {path!r}: {err} (is its folder on PYTHONPATH?)") from None
    try:
        return getattr(module, attribute)
    except AttributeError:
        raise ValueError(f"module {module_name!r} has no {attribute!r} (for {path!r})") from None


def system_label(cls: type[ParametricEnv]) -> str:
    """How messages name a system: its short name, else its import path."""
    return cls.system_name or f"{cls.__module__}.{cls.__qualname__}"


def resolve_system(system: Any) -> type[ParametricEnv]:
    """The env class of ``system``: a registered short name or the import path of a ParametricEnv subclass.

    Example:
        >>> resolve_system("ks").__name__, resolve_system("hyperrl.envs.GyreEnv").__name__
        ('KSEnv', 'GyreEnv')
    """
    if isinstance(system, str) and system in SYSTEMS:
        return SYSTEMS[system]
    system = CONFIGURED_SYSTEMS.get(system, system) if isinstance(system, str) else system
    if not isinstance(system, str) or "." not in system:
        raise ValueError(
            f"unknown env system {system!r}; choose one of {sorted([*SYSTEMS, *CONFIGURED_SYSTEMS])} or the import "
            "path of a ParametricEnv subclass (my_package.envs.MyEnv)"
        )
    cls = import_object(system)
    if not (inspect.isclass(cls) and issubclass(cls, ParametricEnv)):
        raise ValueError(f"env system {system!r} is not a subclass of hyperrl.envs.ParametricEnv")
    return cls


def env_keywords(cls: type[ParametricEnv]) -> dict[str, inspect.Parameter]:
    """The configuration keywords of ``cls``'s constructor (all but the ones :func:`make_env` sets)."""
    return {
        name: p
        for name, p in inspect.signature(cls.__init__).parameters.items()
        if p.kind is p.KEYWORD_ONLY and name not in TRAINER_SET_ENV_ARGS
    }


def make_env(
    env_cfg: Mapping[str, Any],
    *,
    batch_size: int,
    seed: int,
    device: torch.device | str = "cpu",
    max_steps: int | None = None,
) -> ParametricEnv:
    """Instantiate ``env_cfg``: ``system`` picks the class, every other key but ``name`` is a kwarg.

    A key the constructor does not take is a one-line ``ValueError`` naming the keys it does take.

    Example:
        >>> env = make_env({"name": "gyre", "system": "gyre", "A_range": [0.1, 0.1]}, batch_size=4, seed=0)
        >>> env.batch_size
        torch.Size([4])
        >>> try:
        ...     make_env({"system": "gyre", "A_rnge": [0.1, 0.1]}, batch_size=1, seed=0)
        ... except ValueError as err:
        ...     print(str(err)[:40])
        env.A_rnge: unknown key; GyreEnv takes A
    """
    kwargs = {k: v for k, v in dict(env_cfg).items() if k not in ("name", "system")}
    kwargs = {k: tuple(v) if isinstance(v, list | tuple) else v for k, v in kwargs.items()}
    cls = resolve_system(env_cfg.get("system"))
    known = env_keywords(cls)
    takes_any = any(p.kind is p.VAR_KEYWORD for p in inspect.signature(cls.__init__).parameters.values())
    for key in kwargs:
        if key not in known and not takes_any:
            raise ValueError(f"env.{key}: unknown key; {cls.__name__} takes {', '.join(known)}")
    if max_steps is not None:
        kwargs["max_steps"] = int(max_steps)
    try:
        return cls(batch_size=[batch_size], seed=seed, device=device, **kwargs)
    except TypeError as err:  # e.g. a missing required keyword
        raise ValueError(f"env {env_cfg.get('name', env_cfg.get('system'))}: {err}") from None

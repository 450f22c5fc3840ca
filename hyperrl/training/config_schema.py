"""Hydra structured-config schemas of ``conf/``: the contract that the yaml files fill with readable defaults.

The schemas are built from the library's own dataclasses and signatures, so that they follow them:
:class:`~hyperrl.agents.AgentConfig` (plus the agent's ``name``), :class:`~hyperrl.training.protocol.Protocol`, one
per env system of :data:`~hyperrl.envs.SYSTEMS` (the constructor's keyword arguments, minus the ones the
trainer sets), and the logger (:class:`LoggerConfig`). Importing this module registers them in Hydra's
``ConfigStore``: whatever composes ``conf/config.yaml`` imports it first (``train.py``, ``tests/smoke_config.py``,
the notebooks; the library itself never does, so nothing imports back); ``conf/config.yaml`` names :data:`TRAIN_SCHEMA`
first in its defaults list and every ``conf/env/*.yaml`` names its system's schema (``schema_gyre``,
``schema_ks``), so Hydra itself rejects a wrong type or an unknown key at composition, before any work.

Example:
    >>> from hydra import compose, initialize_config_dir
    >>> from hyperrl.training.config_schema import one_line
    >>> from pathlib import Path
    >>> conf = str(Path(__file__).resolve().parents[2] / "conf")
    >>> with initialize_config_dir(config_dir=conf, version_base="1.3"):
    ...     try:
    ...         compose("config", overrides=["agent.actor_lr=abc"])
    ...     except Exception as err:
    ...         print(one_line(err))
    agent.actor_lr=abc: expected a number (float), got 'abc' (str)
"""

from __future__ import annotations

import dataclasses
import functools
import inspect
import logging
import operator
import types
import typing
from collections.abc import Mapping, Sequence
from dataclasses import MISSING as NO_DEFAULT
from dataclasses import dataclass, field
from typing import Any, Union

from hydra.core.config_store import ConfigStore
from omegaconf import MISSING, OmegaConf
from omegaconf.errors import ConfigKeyError, OmegaConfBaseException, ValidationError

from hyperrl.agents import AgentConfig
from hyperrl.envs import SYSTEMS
from hyperrl.envs.factory import TRAINER_SET_ENV_ARGS
from hyperrl.training.protocol import Protocol

__all__ = [
    "TRAIN_SCHEMA",
    "AgentSchema",
    "ProtocolSchema",
    "ENV_SCHEMAS",
    "WandbConfig",
    "LoggerConfig",
    "TrainSchema",
    "env_schema_name",
    "check_env_config",
    "register",
    "one_line",
]

log = logging.getLogger(__name__)

TRAIN_SCHEMA = "train_schema"
# Constructor arguments of an env that the trainer sets itself (make_env): not configuration keys.
_PRIMITIVES = (int, float, bool, str)


# ---------------------------------------------------------------------------- Python hints -> OmegaConf
def _schema_type(hint: Any) -> Any:
    """The annotation OmegaConf can check for ``hint``; ``None`` where it cannot express it.

    Tuples become lists (yaml and the command line write lists; the library converts them back),
    ``X | None`` stays optional, a union of primitives stays a union, and dataclasses and ``dict[str, X]`` stay.
    """
    if hint in _PRIMITIVES or hint is Any:
        return hint
    if dataclasses.is_dataclass(hint):  # a typed record (a gymnasium env's parameter): OmegaConf checks its fields
        return hint
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (dict, Mapping) and len(args) == 2 and args[0] is str:
        value = _schema_type(args[1])
        return None if value is None else dict[str, value]
    if origin in (Union, types.UnionType):
        members = [a for a in args if a is not type(None)]
        mapped = [_schema_type(a) for a in members]
        if any(m is None for m in mapped):
            return None
        if len(mapped) > 1 and not all(m in _PRIMITIVES for m in mapped):
            return None  # OmegaConf checks unions of primitives only
        inner = functools.reduce(operator.or_, mapped)
        return inner | None if len(members) < len(args) else inner
    if origin in (tuple, list):
        items = [a for a in args if a is not Ellipsis] or [Any]
        mapped = [_schema_type(a) for a in items]
        if any(m is None for m in mapped) or any(m != mapped[0] for m in mapped):
            return None
        return list[mapped[0]]
    return None


def _schema_value(value: Any) -> Any:
    """A default as OmegaConf holds it: tuples become lists, all the way down."""
    if isinstance(value, tuple | list):
        return [_schema_value(v) for v in value]
    return value


def _field(hint: Any, default: Any) -> tuple[Any, Any]:
    if default is NO_DEFAULT or default is inspect.Parameter.empty:
        return hint, field(default=MISSING)
    default = _schema_value(default)
    if isinstance(default, list | dict):
        return hint, field(default_factory=lambda value=default: _schema_value(value))
    return hint, field(default=default)


def _make_schema(name: str, specs: list[tuple[str, Any, Any]], doc: str) -> type:
    """A dataclass ``name`` of this module (so that configs holding it pickle, e.g. to joblib workers)."""
    cls = dataclasses.make_dataclass(name, [(key, *_field(hint, default)) for key, hint, default in specs])
    cls.__module__ = __name__
    cls.__qualname__ = name
    cls.__doc__ = doc
    globals()[name] = cls
    return cls


def dataclass_schema(name: str, source: type, leading: Sequence[tuple[str, Any, Any]] = ()) -> type:
    """The schema of dataclass ``source``: its fields, typed for OmegaConf, with their defaults."""
    hints = typing.get_type_hints(source)
    specs = list(leading)
    for f in dataclasses.fields(source):
        hint = _schema_type(hints[f.name])
        if f.default is not NO_DEFAULT:
            default = f.default
        else:
            default = f.default_factory() if f.default_factory is not NO_DEFAULT else NO_DEFAULT  # type: ignore[misc]
        if hint is None:  # a type OmegaConf cannot check: the library validates the value itself
            hint = Any
        if hint is Any and default is not NO_DEFAULT and not _plain(default):
            log.debug("%s.%s: default %r is not a config value; the key is left out", source.__name__, f.name, default)
            continue
        specs.append((f.name, hint, default))
    return _make_schema(name, specs, f"Hydra schema of :class:`{source.__module__}.{source.__qualname__}`.")


def _plain(value: Any) -> bool:
    if value is None or isinstance(value, _PRIMITIVES):
        return True
    if isinstance(value, tuple | list):
        return all(_plain(v) for v in value)
    return False


def _env_specs(system: str, env_cls: type) -> list[tuple[str, Any, Any]]:
    hints = typing.get_type_hints(env_cls.__init__)
    specs: list[tuple[str, Any, Any]] = [("name", str, NO_DEFAULT), ("system", str, system)]
    for param in inspect.signature(env_cls.__init__).parameters.values():
        if param.name == "self" or param.name in TRAINER_SET_ENV_ARGS or param.kind is not param.KEYWORD_ONLY:
            continue
        hint = _schema_type(hints.get(param.name, Any))
        if hint is None or not _plain(param.default if param.default is not param.empty else None):
            continue  # e.g. dtype: not expressible in yaml
        specs.append((param.name, hint, param.default))
    return specs


def env_schema(system: str, env_cls: type) -> type:
    """The schema of one env system: ``name``, ``system`` and the constructor's configurable keywords."""
    return _make_schema(
        f"{env_cls.__name__}Schema",
        _env_specs(system, env_cls),
        f"Hydra schema of the ``{system}`` system (:class:`{env_cls.__name__}`).",
    )


def check_env_config(env_cfg: Mapping[str, Any]) -> None:
    """Check the env config of a system named by import path against its class's constructor.

    The library's own systems are checked by Hydra at composition (their yaml names ``schema_<system>``); a
    user's class has no registered schema, so its keys and their types are checked here, against a schema
    built from the constructor's signature as the registered ones are. Raises ``ValueError`` in one line.

    Example:
        >>> check_env_config({"name": "g", "system": "hyperrl.envs.GyreEnv", "A_range": [0.1, 0.2]})
        >>> try:
        ...     check_env_config({"name": "g", "system": "hyperrl.envs.GyreEnv", "A_range": [0.1, "x"]})
        ... except ValueError as err:
        ...     print(err)
        env.A_range[1]=x: expected a number (float), got 'x' (str)
    """
    from hyperrl.envs.factory import resolve_system  # imported here: keeps this module's import block as it was

    system = env_cfg.get("system")
    if system in ENV_SCHEMAS:
        return
    env_cls = resolve_system(system)
    specs = _env_specs(str(system), env_cls)
    keywords = [key for key, _, _ in specs if key not in ("name", "system")]
    for key in env_cfg:
        if key not in ("name", "system") and key not in keywords:
            raise ValueError(f"env.{key}: unknown key; {env_cls.__name__} takes {', '.join(keywords)}")
    fields = [(key, *_field(hint, default)) for key, hint, default in specs]
    schema = dataclasses.make_dataclass(f"{env_cls.__name__}Schema", fields)
    try:
        OmegaConf.merge(OmegaConf.create({"env": OmegaConf.structured(schema)}), {"env": dict(env_cfg)})
    except OmegaConfBaseException as err:
        raise ValueError(one_line(err)) from None


def env_schema_name(system: str) -> str:
    """The ConfigStore name (group ``env``) of ``system``'s schema, for an env yaml's defaults list."""
    return f"schema_{system}"


AgentSchema = dataclass_schema("AgentSchema", AgentConfig, [("name", str, NO_DEFAULT)])
ProtocolSchema = dataclass_schema("ProtocolSchema", Protocol)
ENV_SCHEMAS: dict[str, type] = {system: env_schema(system, cls) for system, cls in SYSTEMS.items()}


@dataclass
class WandbConfig:
    """Weights & Biases through TorchRL's ``WandbLogger`` (:class:`hyperrl.training.loggers.WandbRun`)."""

    mode: str = "offline"  # offline | online | disabled
    project: str = "hyperrl"


@dataclass
class LoggerConfig:
    """What a run reports while it trains."""

    progress: bool = True  # tqdm bar
    wandb: WandbConfig = field(default_factory=WandbConfig)


@dataclass
class CollectorConfig:
    """How the training ``Collector`` runs (:func:`hyperrl.training.collection.make_collector`)."""

    # The default is what runs made before the option did; conf/config.yaml sets false (benchmarks/collect.py).
    reset_at_each_iter: bool = True


@dataclass
class TrainSchema:
    """``conf/config.yaml``: one training run. ``env`` is typed by its system's schema (the env yaml's defaults)."""

    env: Any = MISSING
    agent: AgentSchema = MISSING  # type: ignore[valid-type]
    protocol: ProtocolSchema = MISSING  # type: ignore[valid-type]
    seed: int = 0
    device: str = "auto"
    torch_threads: int | None = 1  # null or 0: torch's default
    precision: str = "fp32"  # fp32 | bf16 | bf16-matmul (hyperrl.nets.precision; checked by the trainer)
    # what the policy sees as mu while training: true | nominal | noisy:SIGMA | sysid | learned:PATH
    # (hyperrl.estimation; checked by the trainer). true leaves the run exactly as before the option.
    params_source: str = "true"
    # PATH: a fresh run's actor starts from the policy there (an actor.pt or its run folder), e.g. a DAgger run's
    # for SHAC to fine-tune (hyperrl.agents.policy.warm_start). null: from the seed's random weights.
    init_actor: str | None = None
    resume: Any = "auto"  # true | false | auto (checked by the trainer: OmegaConf has no bool-or-str type)
    overwrite: bool = False  # true: remove the run folder's old run first (hyperrl.training.train.decide_resume)
    logger: LoggerConfig = field(default_factory=LoggerConfig)
    collector: CollectorConfig = field(default_factory=CollectorConfig)


def register(store: ConfigStore | None = None) -> None:
    """Put the schemas in Hydra's ``ConfigStore`` (idempotent)."""
    store = store or ConfigStore.instance()
    store.store(name=TRAIN_SCHEMA, node=TrainSchema)
    for system, schema in ENV_SCHEMAS.items():
        store.store(group="env", name=env_schema_name(system), node=schema)


register()


# ---------------------------------------------------------------------------- errors in one line
def _type_words(hint: Any) -> str:
    origin, args = typing.get_origin(hint), typing.get_args(hint)
    if origin in (Union, types.UnionType):
        words = [_type_words(a) for a in args if a is not type(None)]
        return " or ".join(words + (["null"] if type(None) in args else []))
    if origin is dict:
        return "a mapping"
    if origin is list:
        return f"a list of {_type_words(args[0]).removeprefix('a ').removeprefix('an ')}s" if args else "a list"
    return {
        int: "an integer (int)",
        float: "a number (float)",
        bool: "true or false (bool)",
        str: "a string (str)",
    }.get(hint, getattr(hint, "__name__", str(hint)))


def _expected(err: OmegaConfBaseException) -> str | None:
    """The type the schema expects where ``err`` happened, in words."""
    parent, key = getattr(err, "object_type", None), getattr(err, "key", None)
    if parent is not None and dataclasses.is_dataclass(parent) and isinstance(key, str):
        hints = typing.get_type_hints(parent)
        if key in hints:
            return _type_words(hints[key])
    ref = getattr(err, "ref_type_str", None) or ""
    if ref.startswith("List[") and isinstance(key, int):
        return {"int": "an integer (int)", "float": "a number (float)", "str": "a string (str)"}.get(ref[5:-1])
    return None


def _known_keys(err: OmegaConfBaseException) -> list[str] | None:
    parent = getattr(err, "object_type", None)
    if parent is not None and dataclasses.is_dataclass(parent):
        return sorted(f.name for f in dataclasses.fields(parent))
    return None


def _squash(text: str) -> str:
    return " ".join(str(text).split())


def one_line(err: BaseException) -> str:
    """A Hydra or OmegaConf composition error as one line naming the key, the value and the expected type.

    Example:
        >>> from omegaconf import OmegaConf
        >>> cfg = OmegaConf.structured(ProtocolSchema)
        >>> try:
        ...     cfg.batch_size = "many"
        ... except Exception as err:
        ...     print(one_line(err))
        protocol.batch_size=many: expected an integer (int), got 'many' (str)
    """
    if isinstance(getattr(err, "override", None), str):  # Hydra's override grammar: name the override
        return f"cannot parse the override {err.override!r}: {_squash(str(err).splitlines()[0])}"
    cause = err
    while not isinstance(cause, OmegaConfBaseException) and cause.__cause__ is not None:
        cause = cause.__cause__
    if not isinstance(cause, OmegaConfBaseException):
        return _squash(err)
    full_key = str(getattr(cause, "full_key", "") or "")
    if full_key and getattr(cause, "object_type", None) is ProtocolSchema and not full_key.startswith("protocol"):
        full_key = f"protocol.{full_key}"  # a bare ProtocolSchema node (as in the example above)
    if isinstance(cause, ValidationError) and full_key:
        value = getattr(cause, "value", None)
        expected = _expected(cause)
        if expected is not None:
            shown = value if isinstance(value, str) else repr(value)
            return f"{full_key}={shown}: expected {expected}, got {value!r} ({type(value).__name__})"
    if isinstance(cause, ConfigKeyError | AttributeError) and full_key:
        known = _known_keys(cause)
        where = full_key.rpartition(".")[0] or "the config"
        hint = f"; known keys of {where}: {', '.join(known)}" if known else ""
        return f"unknown key {full_key}{hint}"
    outer = _squash(err) if err is not cause else ""
    inner = _squash(getattr(cause, "msg", None) or str(cause).split("\n")[0])
    return f"{outer}: {inner}" if outer and inner not in outer else (outer or inner)


def describe(cfg: Mapping[str, Any]) -> str:
    """``env/agent/protocol seed k``: how an error message names one run of a sweep."""
    env, agent, protocol = (dict(cfg.get(k) or {}).get("name", "?") for k in ("env", "agent", "protocol"))
    return f"{env}/{agent}/{protocol} seed {cfg.get('seed')}"

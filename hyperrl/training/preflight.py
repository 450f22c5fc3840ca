"""The preflight of a training command: every run it asks for, composed as Hydra will and checked, before Hydra starts.

:func:`preflight` composes each run of the command line (each job of a sweep too) against the schemas of
:mod:`hyperrl.training.config_schema`, and runs the trainer's own checks on each (``train(..., check_only=True)``:
the protocol's cross-field rules, the env and agent, the checkpoint to resume from), so that bad input is one line
``error: …`` before anything is written.

Hydra has no public API that composes a sweep's jobs as its launcher will (the basic sweeper's expansion, the
``--config-dir`` search path, the parsed command line), so :func:`compose_runs` uses ``hydra._internal``, pinned
to the versions it was checked on (``HYDRA_CHECKED``; ``tests/test_entry_points.py`` fails on any other).
"""

from __future__ import annotations

from pathlib import Path

from omegaconf import DictConfig, open_dict

from hyperrl.common.cli import check_output_folder
from hyperrl.common.errors import ConfigError, fail
from hyperrl.training.config_schema import check_env_config, describe, one_line
from hyperrl.training.train import train

__all__ = ["CONF", "HYDRA_CHECKED", "preflight", "compose_runs", "check_group_choices", "check_threads"]

# The package's Hydra configs: conf/ at the root of the source tree (an editable install's clone).
CONF = Path(__file__).resolve().parents[2] / "conf"
# The hydra-core releases whose private composition API compose_runs was checked on (>= first, < second).
HYDRA_CHECKED = ("1.3", "1.4")
GROUPS = ("env", "agent", "protocol")


def _config_dirs(argv: list[str]) -> list[Path]:
    """The package's ``conf/`` and the ``--config-dir``/``-cd`` folder of the command line, if any."""
    dirs = [CONF]
    for i, arg in enumerate(argv):
        if arg in ("--config-dir", "-cd") and i + 1 < len(argv):
            dirs.append(Path(argv[i + 1]))
        elif arg.startswith("--config-dir="):
            dirs.append(Path(arg.partition("=")[2]))
    return dirs


def check_group_choices(argv: list[str]) -> None:
    """Fail in one line on ``env=nope`` instead of Hydra's multi-line report.

    The choices are the yaml files of the group in ``conf/`` and in the ``--config-dir`` folder.
    """
    dirs = _config_dirs(argv)
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.lstrip("+~")
        if not sep or key not in GROUPS or arg.startswith("-"):
            continue
        known = sorted({p.stem for folder in dirs for p in (folder / key).glob("*.yaml")})
        for choice in value.split(","):
            if choice not in known:
                raise ConfigError(f"unknown {key} {choice!r}; choose one of {known}")


def check_threads(cfg: DictConfig) -> None:
    threads = cfg.get("torch_threads")
    if threads is not None and threads < 0:
        raise ConfigError(f"torch_threads must be >= 1, or 0 or null for torch's default, got {threads}")


def _task_config(cfg: DictConfig) -> DictConfig:
    """The config the task function receives: the composed one without its ``hydra`` node."""
    task = cfg.copy()
    with open_dict(task):
        task.pop("hydra", None)
    return task


def _job_dir(cfg: DictConfig, sweep_dir: Path | None = None, job_num: int = 0) -> Path:
    """The output folder Hydra will give this job: ``hydra.run.dir``, or ``sweep_dir`` / ``hydra.sweep.subdir``.

    ``sweep_dir`` is the master config's, resolved once as Hydra does (a ``${now:...}`` in it is one time).
    """
    from hydra.core.hydra_config import HydraConfig

    if sweep_dir is not None:
        with open_dict(cfg.hydra.job):
            cfg.hydra.job.num = job_num  # as the launcher sets it, for a subdir such as ${hydra.job.num}
    HydraConfig.instance().set_config(cfg)  # as Hydra does before a job: for ${hydra:runtime.choices.GROUP}
    if sweep_dir is None:
        return Path(str(cfg.hydra.run.dir))
    return sweep_dir / str(cfg.hydra.sweep.subdir)


def compose_runs(argv: list[str]) -> list[tuple[DictConfig, Path]] | None:
    """Every run of this command line, composed as Hydra will compose it, with its output folder.

    ``None`` for a command that runs nothing (``--help``, ``--cfg``, ``--info``, ...), after composing it.
    """
    from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
    from hydra._internal.hydra import Hydra
    from hydra._internal.utils import create_automatic_config_search_path, get_args_parser
    from hydra.core.global_hydra import GlobalHydra
    from hydra.core.override_parser.overrides_parser import OverridesParser
    from hydra.types import RunMode

    parser = get_args_parser()
    parser.error = lambda message: fail(f"train: {message}")  # type: ignore[method-assign]
    args = parser.parse_args(argv)
    if args.help or args.hydra_help or args.shell_completion:
        return None
    config_path = args.config_path or str(CONF)
    search_path = create_automatic_config_search_path(str(Path(__file__).resolve()), None, config_path)
    if args.config_dir is not None:
        search_path.prepend("command-line", f"file://{Path(args.config_dir).resolve()}")
    config_name = args.config_name or "config"
    overrides = list(args.overrides)
    GlobalHydra.instance().clear()
    app = Hydra.create_main_hydra2(task_name="train", config_search_path=search_path)
    try:
        mode = app.get_mode(config_name=config_name, overrides=overrides)
        multirun = mode == RunMode.MULTIRUN if mode is not None else args.multirun
        multirun = multirun or bool(args.multirun)
        overrides.append(f"hydra.mode={'MULTIRUN' if multirun else 'RUN'}")
        master = app.compose_config(
            config_name, overrides, run_mode=RunMode.MULTIRUN if multirun else RunMode.RUN, with_log_configuration=False
        )
        if args.cfg is not None or args.info is not None:
            return None
        if not multirun:
            return [(master, _job_dir(master))]
        if master.hydra.sweeper.get("_target_") != "hydra._internal.core_plugins.basic_sweeper.BasicSweeper":
            return []  # another sweeper chooses its jobs as it goes: only the composition above is checked
        params = [f"{key}={value}" for key, value in (master.hydra.sweeper.get("params") or {}).items()]
        parsed = OverridesParser.create(config_loader=app.config_loader).parse_overrides([*params, *args.overrides])
        runs, sweep_dir = [], Path(str(master.hydra.sweep.dir))
        for batch in BasicSweeper.split_arguments(parsed, master.hydra.sweeper.get("max_batch_size")):
            for job_overrides in batch:
                job = app.config_loader.load_sweep_config(master, list(job_overrides))
                runs.append((job, _job_dir(job, sweep_dir, len(runs))))
        return runs
    finally:
        GlobalHydra.instance().clear()


def check_distinct_folders(runs: list[tuple[DictConfig, Path]]) -> None:
    """Refuse a sweep two of whose jobs would write to one folder: the second would take the first one's run."""
    jobs_by_folder: dict[Path, list[int]] = {}
    for number, (_, run_dir) in enumerate(runs):
        jobs_by_folder.setdefault(run_dir.resolve(), []).append(number)
    for folder, numbers in jobs_by_folder.items():
        if len(numbers) > 1:
            jobs = ", ".join(f"#{n} ({describe(_task_config(runs[n][0]))})" for n in numbers)
            raise ConfigError(
                f"jobs {jobs} would all write to {folder}: give each job its own folder (hydra.sweep.subdir)"
            )


def preflight(argv: list[str]) -> None:
    """Compose and check every run of ``argv`` before Hydra starts (and writes its ``.hydra/`` folders).

    Raises :class:`ConfigError` with one line naming the run (in a sweep), the key, the value and the rule.
    """
    check_group_choices(argv)
    try:
        runs = compose_runs(argv)
    except ConfigError:
        raise
    except Exception as err:  # Hydra's and OmegaConf's composition errors, override syntax, missing files
        raise ConfigError(one_line(err)) from None
    check_distinct_folders(runs or [])
    for cfg, run_dir in runs or ():
        task = _task_config(cfg)
        try:
            check_threads(task)
            try:
                check_env_config(task.env)  # a system named by import path: its keys against its constructor
            except ValueError as err:
                raise ConfigError(str(err)) from None
            try:  # Hydra would create it with a traceback; a probe that leaves nothing behind
                check_output_folder(run_dir, "hydra.sweep.dir" if "MULTI" in str(cfg.hydra.mode) else "hydra.run.dir")
            except ConfigError as err:
                raise ConfigError(str(err)) from None
            train(task, run_dir, check_only=True)
        except ConfigError as err:
            raise ConfigError(f"{describe(task)}: {err}" if len(runs) > 1 else str(err)) from None

"""``python -m hyperrl.estimation fit|accuracy|robustness``: train an estimator, measure it, measure the policies.

    python -m hyperrl.estimation fit --env gyre_param --window 20 --out DIR [--policy RUN] [--episodes N] [--epochs E]
    python -m hyperrl.estimation accuracy --env gyre_param --windows 5 10 20 --out DIR [--learned PATH...]
    python -m hyperrl.estimation robustness RUN... --out DIR [--sigmas 0 0.05 0.1 0.2 0.5] [--sources ...]

``--env`` is a name of ``conf/env/`` or an env yaml. Bad input is one line ``error: ...`` and exit code 2,
before any work: every argument of the subcommand is checked first (sizes and counts at least 1, or 2 for
windows and episodes where an estimate needs them, margins and sigmas finite and >= 0, windows no longer than
an episode, the env, the output folder, the runs, policies and estimator files readable and of the env's
system), then the work starts. ``--out`` is refused, before any work too, when it holds outputs of another
command or of other inputs, unless ``--overwrite`` (:mod:`hyperrl.common.outputs`); the three subcommands share a
folder (their files never share a name), and robustness run again on the same inputs resumes from its
``robustness_returns.jsonl``.
"""

from __future__ import annotations

import json
import logging
import math
import time
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # a command-line tool writes files; it never opens windows

import numpy as np  # noqa: E402
import torch  # noqa: E402
from tqdm.auto import tqdm  # noqa: E402

from hyperrl.agents.policy import load_policy  # noqa: E402
from hyperrl.common.cli import OneLineArgumentParser, add_overwrite_option  # noqa: E402
from hyperrl.common.errors import ConfigError, fail  # noqa: E402
from hyperrl.common.files import write_csv  # noqa: E402
from hyperrl.common.outputs import (
    input_path,  # noqa: E402
    staged_outputs,  # noqa: E402
)
from hyperrl.common.run_folder import agent_label, find_runs, run_inputs  # noqa: E402
from hyperrl.envs import make_env  # noqa: E402
from hyperrl.envs.factory import resolve_system, system_label  # noqa: E402
from hyperrl.estimation.arguments import (  # noqa: E402
    check_common,
    check_env,
    check_estimator,
    check_out,
    env_input,
    finite,
    load_env_config,
    positive,
    window_fits,
    with_max_steps,
)
from hyperrl.estimation.base import window_tensordict  # noqa: E402
from hyperrl.estimation.common import DEFAULT_MARGIN, physical_index, training_ranges, widened_config  # noqa: E402
from hyperrl.estimation.learned import ESTIMATOR_FILE, LearnedEstimator, fit_estimator, simulate_windows  # noqa: E402
from hyperrl.estimation.robustness import (  # noqa: E402
    RETURNS_FILE,
    ROBUSTNESS_COLUMNS,
    measure,
    read_returns,
    read_run_config,
    robustness_figures,
)
from hyperrl.estimation.spec import ParamsSpec, parse_params_source  # noqa: E402
from hyperrl.estimation.sysid import SystemIdentification  # noqa: E402

log = logging.getLogger("hyperrl.estimation")


# ---------------------------------------------------------------------------- fit
def _fit(args) -> int:
    positive(args.window, "window")
    positive(args.episodes, "episodes", 2)
    positive(args.epochs, "epochs")
    for width in args.hidden:
        positive(width, "hidden")
    finite(args.margin, "margin")
    env_cfg = load_env_config(args.env)
    window_fits(args.window, env_cfg, args.max_steps, "--window")
    check_out(
        args, env=env_input(args.env, args.out), window=args.window,
        policy=None if args.policy is None else run_inputs([args.policy], args.out)[0],
        **{key: getattr(args, key) for key in ("episodes", "epochs", "hidden", "margin")},
    )  # fmt: skip
    policy = None
    if args.policy is not None:
        try:
            policy = load_policy(args.policy)
        except (OSError, ValueError, RuntimeError, KeyError) as err:
            raise ConfigError(f"--policy {args.policy}: cannot load its policy ({err})") from None
        if policy.record["env"].get("system") != env_cfg["system"]:
            raise ConfigError(f"--policy {args.policy} is a policy of another system")
    torch.set_num_threads(args.threads)
    start = time.perf_counter()
    estimator = fit_estimator(
        env_cfg, args.window, episodes=args.episodes, epochs=args.epochs, hidden=tuple(args.hidden),
        policy=policy, policy_name=None if args.policy is None else str(args.policy), seed=args.seed,
        max_steps=args.max_steps, margin=args.margin,
    )  # fmt: skip
    estimator.info["seconds"] = round(time.perf_counter() - start, 1)
    with staged_outputs(args.out) as scratch:
        estimator.save(scratch / ESTIMATOR_FILE)
    log.info("wrote %s (held-out MAE %s, %.0f s)", args.out / ESTIMATOR_FILE, estimator.info["validation_mae"],
             estimator.info["seconds"])  # fmt: skip
    return 0


# ---------------------------------------------------------------------------- accuracy
def _accuracy_rows(env_cfg, name: str, estimator, data, inside, seconds_per_estimate):
    env = make_env(env_cfg, batch_size=1, seed=0)
    index, ranges = physical_index(env), training_ranges(env)
    window = data["observation"].shape[1]
    td = window_tensordict(data["observation"], data["action"], data["params"])
    start = time.perf_counter()
    estimate = estimator.estimate(td)[:, index].double() if estimator is not None else None
    seconds = (time.perf_counter() - start) / len(td)
    truth = data["params"][:, index].double()
    if estimate is None:  # the nominal reference
        estimate = ranges.mean(-1).expand_as(truth)
    error = (estimate - truth).abs()
    rows = []
    for j, param in enumerate(env.physical_params):
        for flag in (True, False):
            rows_ = inside == flag
            if rows_.any():
                e = error[rows_, j]
                rows.append(
                    [env_cfg["name"], name, window, param, flag, f"{float(e.mean()):.6g}",
                     f"{float(e.pow(2).mean().sqrt()):.6g}", f"{float(e.mean() / (ranges[j, 1] - ranges[j, 0])):.6g}",
                     int(rows_.sum()), f"{seconds_per_estimate or seconds:.3g}"]
                )  # fmt: skip
    return rows


def _accuracy(args) -> int:
    for w in args.windows:
        positive(w, "windows", 2)  # sysid fits at least one transition
    positive(args.episodes, "episodes", 2)
    positive(args.iterations, "iterations", 0)  # 0: sysid's estimate is its best start
    positive(args.starts, "starts")
    env_cfg = with_max_steps(load_env_config(args.env), args.max_steps)
    system = resolve_system(env_cfg["system"])
    if system.identification_problem is None:
        raise ConfigError(
            f"{system_label(system)} has no identification problem: accuracy measures sysid, which cannot "
            "estimate its mu"
        )
    for w in args.windows:
        window_fits(w, env_cfg, args.max_steps, "--windows")
    check_out(
        args, env=env_input(args.env, args.out), windows=args.windows,
        learned=[input_path(path, args.out) for path in args.learned or []],
        **{key: getattr(args, key) for key in ("episodes", "iterations", "starts")},
    )  # fmt: skip
    learned = []
    for path in args.learned or []:
        try:
            estimator = LearnedEstimator.load(path)
        except (OSError, ValueError, KeyError, RuntimeError) as err:
            raise ConfigError(f"--learned {path}: {err}") from None
        check_estimator(estimator, path, env_cfg)
        window_fits(estimator.window, env_cfg, args.max_steps, f"--learned {path}")
        learned.append(estimator)
    torch.set_num_threads(args.threads)
    rows = []
    windows = sorted(set(args.windows) | {e.window for e in learned})
    for window in tqdm(windows, desc="windows", unit="window"):
        data = simulate_windows(
            env_cfg, window, args.episodes, seed=args.seed, margin=DEFAULT_MARGIN, windows_per_episode=1,
            max_steps=args.max_steps,
        )  # fmt: skip
        env = make_env(env_cfg, batch_size=1, seed=0)
        truth, ranges = data["params"][:, physical_index(env)].double(), training_ranges(env)
        inside = ((truth >= ranges[:, 0]) & (truth <= ranges[:, 1])).all(-1)
        rows += _accuracy_rows(env_cfg, "nominal", None, data, inside, 0.0)
        if window in args.windows:
            sysid = SystemIdentification(env_cfg, iterations=args.iterations, starts=args.starts)
            rows += _accuracy_rows(env_cfg, "sysid", sysid, data, inside, None)
        for estimator in learned:
            if estimator.window == window:
                rows += _accuracy_rows(env_cfg, "learned", estimator, data, inside, None)
    header = ["env", "estimator", "window", "param", "in_training_range", "mae", "rmse", "mae_over_width",
              "windows", "seconds_per_estimate"]  # fmt: skip
    with staged_outputs(args.out) as scratch:
        write_csv(scratch / f"accuracy_{env_cfg['name']}.csv", header, rows)
    for row in rows:
        log.info("%s", ",".join(str(v) for v in row))
    return 0


# ---------------------------------------------------------------------------- robustness
def _sources(args) -> list[ParamsSpec]:
    if not all(math.isfinite(s) and s >= 0 for s in args.sigmas):
        raise ConfigError(f"--sigmas must be finite numbers >= 0, got {' '.join(f'{s:g}' for s in args.sigmas)}")
    texts = ["true", *(f"noisy:{s:g}" for s in args.sigmas if s != 0), *(args.sources or [])]
    specs = []
    for text in dict.fromkeys(texts):
        try:
            specs.append(parse_params_source(text))
        except ValueError as err:
            raise ConfigError(f"--sources: {err}") from None
    return specs


def _robustness(args) -> int:
    positive(args.episodes, "episodes")
    positive(args.window, "window", 2)  # sysid fits at least one transition
    positive(args.every, "every")
    finite(args.margin, "margin")
    specs = _sources(args)
    runs = find_runs(args.runs)
    configs = {run: read_run_config(run) for run in runs}
    envs = {c["env"]["name"] for c in configs.values()}
    if len(envs) > 1:
        raise ConfigError(f"the runs are of different envs ({', '.join(sorted(envs))}); give one env's runs")
    env_cfg = with_max_steps(next(iter(configs.values()))["env"], args.max_steps)
    check_env(env_cfg, f"the runs' env {env_cfg['name']}")
    for spec in specs:
        try:
            spec.check_env(env_cfg)
        except ValueError as err:
            raise ConfigError(str(err)) from None
        if spec.kind == "sysid":
            window_fits(args.window, env_cfg, args.max_steps, "--window (sysid)")
        if spec.estimator is not None:
            check_estimator(spec.estimator, spec.path, env_cfg)
            window_fits(spec.estimator.window, env_cfg, args.max_steps, f"--sources {spec.label}")
    sources = [f"learned:{input_path(s.path, args.out)}" if s.kind == "learned" else s.label for s in specs]
    check_out(
        args, runs=run_inputs(args.runs, args.out), sources=sources,
        **{key: getattr(args, key) for key in ("episodes", "window", "every", "margin")},
    )  # fmt: skip
    out: Path = args.out
    returns_file = out / RETURNS_FILE
    settings = {k: getattr(args, k) for k in ("episodes", "seed", "margin", "window", "every", "max_steps")}
    done = read_returns(returns_file, settings)
    # Every policy still to be measured is read now: a damaged actor.pt stops the command before any work.
    policies = {}
    for run in runs:
        if any((str(run), spec.label) not in done for spec in specs):
            try:
                policies[run] = load_policy(run)
            except (OSError, ValueError, RuntimeError, KeyError) as err:
                raise ConfigError(f"{run}: cannot load its policy ({err})") from None
    torch.set_num_threads(args.threads)
    out.mkdir(parents=True, exist_ok=True)
    # The same episodes for every run and source: mu over the training range widened by the margin.
    wide = make_env(widened_config(env_cfg, args.margin), batch_size=args.episodes, seed=args.seed,
                    max_steps=args.max_steps)  # fmt: skip
    nan = torch.full((1, args.episodes, wide.params_dim), float("nan"), dtype=torch.float64)
    start = wide.shared_starts(nan).reshape(-1)
    index, ranges = physical_index(wide), training_ranges(make_env(env_cfg, batch_size=1, seed=0))
    truth = start["params"][:, index].double()
    inside = ((truth >= ranges[:, 0]) & (truth <= ranges[:, 1])).all(-1)
    rows, errors = [], {}
    for run in tqdm(runs, desc="runs", unit="run"):
        config = configs[run]
        for spec in specs:
            key = (str(run), spec.label)
            if key not in done:
                done[key] = {"run": str(run), "source": spec.label, "settings": settings,
                             **measure(env_cfg, policies[run], spec, start, truth, ranges, args)}  # fmt: skip
                with open(returns_file, "a") as fh:
                    fh.write(json.dumps(done[key]) + "\n")
            if "estimation_error" in done[key] and spec.label not in errors:
                errors[spec.label] = np.asarray(done[key]["estimation_error"])
            returns = torch.tensor(done[key]["returns"], dtype=torch.float64)
            for flag in (True, False):
                r = returns[inside == flag]
                if r.numel():
                    rows.append(
                        [env_cfg["name"], agent_label(config), config["seed"], spec.label,
                         spec.sigma if spec.kind == "noisy" else (0.0 if spec.kind == "true" else ""),
                         f"{float(r.mean()):.6g}", f"{float(r.std(unbiased=False)):.6g}", r.numel(), flag]
                    )  # fmt: skip
    with staged_outputs(out) as scratch:
        write_csv(scratch / "robustness.csv", ROBUSTNESS_COLUMNS, rows)
        robustness_figures(rows, errors, scratch, env_cfg["name"])
    log.info("wrote %s (%d runs x %d sources x %d episodes)", out / "robustness.csv", len(runs), len(specs),
             args.episodes)  # fmt: skip
    return 0


# ---------------------------------------------------------------------------- the parser
def _parser() -> OneLineArgumentParser:
    parser = OneLineArgumentParser(prog="python -m hyperrl.estimation", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=OneLineArgumentParser)
    fit = sub.add_parser("fit", help="train a learned estimator (UP-OSI's OSI)")
    fit.add_argument("--env", required=True, help="a name of conf/env/ or an env yaml")
    fit.add_argument("--window", type=int, required=True, help="steps of (observation, action) it reads")
    fit.add_argument("--out", type=Path, required=True, help="folder for estimator.pt")
    fit.add_argument("--policy", type=Path, default=None, help="a run whose actions half the episodes take")
    fit.add_argument("--episodes", type=int, default=4096, help="simulated episodes (4096)")
    fit.add_argument("--epochs", type=int, default=40)
    fit.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    fit.add_argument("--margin", type=float, default=DEFAULT_MARGIN, help="range widening each side (0.25)")
    acc = sub.add_parser("accuracy", help="estimation error against window length, in and out of range")
    acc.add_argument("--env", required=True)
    acc.add_argument("--windows", type=int, nargs="+", required=True)
    acc.add_argument("--out", type=Path, required=True)
    acc.add_argument("--learned", nargs="*", default=[], help="estimator.pt files (each at its own window)")
    acc.add_argument("--episodes", type=int, default=256, help="held-out episodes, one window each (256)")
    acc.add_argument("--iterations", type=int, default=150, help="sysid Adam steps (150)")
    acc.add_argument("--starts", type=int, default=8, help="sysid starts (8)")
    rob = sub.add_parser("robustness", help="returns of trained policies under each source of mu")
    rob.add_argument("runs", nargs="+", type=Path)
    rob.add_argument("--out", type=Path, required=True)
    rob.add_argument("--sigmas", type=float, nargs="+", default=[0.0, 0.05, 0.1, 0.2, 0.5])
    rob.add_argument("--sources", nargs="*", default=["nominal"], help="more sources: nominal sysid learned:PATH")
    rob.add_argument("--episodes", type=int, default=64, help="episodes per run and source (64)")
    rob.add_argument("--window", type=int, default=20, help="sysid window (20)")
    rob.add_argument("--every", type=int, default=20, help="steps between estimates (20)")
    rob.add_argument("--margin", type=float, default=DEFAULT_MARGIN, help="mu drawn this far beyond the range")
    for p in (fit, acc, rob):
        add_overwrite_option(p)
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--max-steps", type=int, default=None, help="shorter episodes (quick looks)")
        p.add_argument("--threads", type=int, default=1, help="torch intra-op threads (1)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_flush_denormal(True)
    args = _parser().parse_args(argv)
    try:
        check_common(args)
        return {"fit": _fit, "accuracy": _accuracy, "robustness": _robustness}[args.command](args)
    except ConfigError as err:
        fail(str(err))

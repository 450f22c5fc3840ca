"""A peer row: Stable-Baselines3's TD3 and SAC on the gymnasium ids, at the project's budget and evaluation.

SB3 trains on ``hyperrl/DoubleGyreParam-v0`` and the other ids of :mod:`hyperrl.envs.gymnasium_env`
(observation ``z = [observation, params]``), built with the keys of ``conf/env/<env>.yaml``, under the quick
protocol's budget (``conf/protocol/quick.yaml``), collected and updated on the project's schedule:

- ``n_envs = 10`` envs (a ``DummyVecEnv``) collect ``n_envs x max_steps`` frames at a time
  (``train_freq=(max_steps, "step")``), each env starting a fresh episode: an env still mid-episode at the
  end of a collection (another one started after a gyre goal) is reset before the next, as the trainer does;
- after each collection, ``updates_per_episode`` (50) gradient steps per episode it finished (the callback
  sets ``gradient_steps``); the first collection is the warm-up, uniform random actions and no updates
  (``learning_starts = 10 x max_steps`` frames);
- the run ends after the collection in which the finished episodes reach ``--total-episodes`` (200), so a
  gyre run whose episodes end at the goal collects fewer frames, as the project's runs do;
- batch 128, buffer 200,000, gamma 0.99, tau 0.005; TD3: exploration noise 0.1, target policy noise 0.2
  clipped at 0.5, policy delay 2; SAC: automatic entropy tuning from 1.0, target entropy -dim(action).

``--setting project`` trains the project's networks (2 x 256, every learning rate 3e-4, from
``conf/agent/td3.yaml`` and ``sac.yaml``); ``--setting sb3`` leaves the networks and the learning rate to SB3
(TD3 400-300 with 1e-3; SAC 256-256 with 3e-4, the same as the project's). The model is evaluated on the
project's schedule (after the collection whose episodes cross a multiple of ``eval_every`` and at the end) on
the project's evaluation episodes of the seed: ``hyperrl.evaluation.evaluate`` on the evaluation env the trainer
builds (``eval_episodes`` = 100 episodes of the config's env, seeded ``eval_seed(seed)``), deterministic actions
from ``model.predict``. Each seed appends one row to ``--out/sb3_peer.csv`` (a seed already there with the same
env, algorithm, setting and budget is skipped); the end prints the table row of the seeds asked for. A folder of
another command's outputs is refused before any work unless ``--overwrite`` (:mod:`hyperrl.common.outputs`); any
call of this script may add its rows to the folder of its earlier ones, whose rows it never replaces.

    python benchmarks/sb3_peer.py --env gyre_param --algo td3 --setting project --seeds 0 1 2 3 4 --out runs/sb3
    python benchmarks/sb3_peer.py --env ks_param --algo sac --setting sb3 --seeds 0 1 2 3 4 --out runs/sb3
    python benchmarks/sb3_peer.py --env gyre_param --algo td3 --seeds 0 --total-episodes 20 --out /tmp/sb3  # smoke

Needs ``pip install -e '.[sb3]'`` (and ``.[report]`` for the table's IQM).
"""

from __future__ import annotations

import argparse
import csv
import math
import os
import sys
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
from omegaconf import OmegaConf
from tensordict.nn import TensorDictModule

from hyperrl.common.cli import OneLineArgumentParser, add_overwrite_option
from hyperrl.common.errors import ConfigError, fail
from hyperrl.common.machine import machine_record
from hyperrl.common.outputs import Outputs, check_outputs, record_outputs
from hyperrl.envs import make_env
from hyperrl.envs.base import ParametricEnv
from hyperrl.envs.gymnasium_env import GYM_IDS, HypeRLGymEnv, register_gymnasium_envs
from hyperrl.evaluation.rollouts import eval_seed, evaluate
from hyperrl.training.loggers import ProgressBar
from hyperrl.training.protocol import Protocol

CONF = Path(__file__).resolve().parents[1] / "conf"
PROTOCOL = "quick"
# The project's env names and the gymnasium ids of the same systems.
ENV_IDS = {
    "gyre": "hyperrl/DoubleGyre-v0",
    "gyre_param": "hyperrl/DoubleGyreParam-v0",
    "ks": "hyperrl/KuramotoSivashinsky-v0",
    "ks_param": "hyperrl/KuramotoSivashinskyParam-v0",
}
ALGOS = ("td3", "sac")
SETTINGS = ("project", "sb3")
CSV_NAME = "sb3_peer.csv"
# Rows are appended to the CSV, keyed by env, algorithm, setting, budget and seed: its inputs are none, so that
# every call (the tuning study's three settings of two envs) adds to one folder.
OUTPUTS = Outputs("benchmarks/sb3_peer.py", (CSV_NAME,), in_place=(CSV_NAME,))
# The table's columns, then what shows the budget was the project's.
CSV_COLUMNS = [
    "env",
    "agent",
    "setting",
    "seed",
    "final_eval_return",
    "seconds",
    "cpu",
    "algo",
    "total_episodes",
    "max_steps",
    "episodes",
    "frames",
    "updates",
    "train_return",
    "eval_return",
    "evaluations",
    "sb3_version",
    "torch_threads",
]
# A row stands for a seed's run of this configuration and budget: a smoke run's row never stands for a full run's.
RUN_KEY = ("env", "algo", "setting", "total_episodes", "max_steps")
INSTALL_SB3 = "stable-baselines3 is not installed: pip install -e '.[sb3]'"


# ---------------------------------------------------------------------------- the project's configuration
def env_config(name: str) -> dict[str, Any]:
    """``conf/env/<name>.yaml`` without its Hydra ``defaults`` list (what the trainer's ``make_env`` gets)."""
    cfg = OmegaConf.to_container(OmegaConf.load(CONF / "env" / f"{name}.yaml"))
    cfg.pop("defaults", None)
    return cfg  # type: ignore[return-value]


def agent_config(algo: str) -> dict[str, Any]:
    """``conf/agent/<algo>.yaml``: the project's td3 and sac."""
    return OmegaConf.to_container(OmegaConf.load(CONF / "agent" / f"{algo}.yaml"))  # type: ignore[return-value]


def study_protocol(study: str | None) -> dict[str, Any]:
    """The ``protocol:`` keys of ``conf/study/<study>.yaml`` (the study's budget), none without a study."""
    if study is None:
        return {}
    path = CONF / "study" / f"{study}.yaml"
    if not path.is_file():
        known = sorted(p.stem for p in (CONF / "study").glob("*.yaml"))
        raise ConfigError(f"--study {study}: no conf/study/{study}.yaml; choose one of {', '.join(known)}")
    return dict(OmegaConf.to_container(OmegaConf.load(path)).get("protocol") or {})


def quick_protocol(
    total_episodes: int | None = None, max_steps: int | None = None, study: str | None = None
) -> Protocol:
    """``conf/protocol/quick.yaml``'s protocol under ``study``'s keys, with another length where given."""
    protocol = dict(OmegaConf.to_container(OmegaConf.load(CONF / "protocol" / f"{PROTOCOL}.yaml"))["protocol"])
    protocol.update(study_protocol(study))
    if total_episodes is not None:
        protocol["total_episodes"] = total_episodes
    if max_steps is not None:
        protocol["max_steps"] = max_steps
    return Protocol(**protocol)


def gym_env_kwargs(env_cfg: dict[str, Any], max_steps: int) -> dict[str, Any]:
    """The env config's keys as the gymnasium id's keyword arguments: the same system the trainer builds."""
    kwargs = {k: tuple(v) if isinstance(v, list) else v for k, v in env_cfg.items() if k not in ("name", "system")}
    return {**kwargs, "max_steps": max_steps}


# ---------------------------------------------------------------------------- the evaluation
class PredictPolicy(torch.nn.Module):
    """``model.predict(z, deterministic=True)`` on the env's TensorDict, ``z = [observation, params]``.

    ``z`` is built as :class:`~hyperrl.envs.gymnasium_env.HypeRLGymEnv` builds its observation, so the model
    sees in the project's evaluation env what it saw in training.
    """

    def __init__(self, model: Any) -> None:
        super().__init__()
        self.model = model

    def forward(self, observation: torch.Tensor, params: torch.Tensor) -> torch.Tensor:
        z = torch.cat((observation, params), dim=-1).detach().cpu().numpy().astype(np.float32)
        action, _ = self.model.predict(z, deterministic=True)
        return torch.as_tensor(action, dtype=observation.dtype, device=observation.device)


def project_eval_env(env_cfg: dict[str, Any], seed: int, protocol: Protocol) -> ParametricEnv:
    """The evaluation env the trainer builds for ``seed``: ``eval_episodes`` envs seeded ``eval_seed(seed)``."""
    return make_env(env_cfg, batch_size=protocol.eval_episodes, seed=eval_seed(seed), max_steps=protocol.max_steps)


def evaluate_model(model: Any, eval_env: ParametricEnv, seed: int) -> torch.Tensor:
    """The returns of ``model`` (anything with SB3's ``predict``) on the project's evaluation episodes of ``seed``.

    ``hyperrl.evaluation.evaluate`` re-seeds the env with ``eval_seed(seed)``: the same episodes at every call.
    """
    policy = TensorDictModule(PredictPolicy(model), in_keys=["observation", "params"], out_keys=["action"])
    return evaluate(eval_env, policy, eval_seed(seed))["return"]


# ---------------------------------------------------------------------------- the project's schedule
def schedule_callback(protocol: Protocol, evaluate_now: Callable[[], float], bar: ProgressBar) -> Any:
    """An SB3 callback that runs the trainer's loop (Algorithm 2) over SB3's collections.

    SB3 calls ``_on_rollout_start`` before a collection, ``_on_step`` after each vectorised env step and
    ``_on_rollout_end`` after the collection; it then trains ``model.gradient_steps`` steps, past
    ``learning_starts`` only. What the trainer does after a collection's updates (evaluate when due, show
    progress) runs at the start of the next collection, or in :meth:`after_collection` once ``learn`` returns.
    """
    from stable_baselines3.common.callbacks import BaseCallback

    class ProjectSchedule(BaseCallback):
        def __init__(self) -> None:
            super().__init__()
            self.episodes = 0  # finished, as the trainer counts them
            self.frames = 0
            self.episode_returns: list[float] = []
            self.evaluations: list[tuple[int, float]] = []
            self._episodes_before_collection = 0
            self._collection_start = 0.0
            self._running_return = np.zeros(0)
            self._last_dones: np.ndarray | None = None
            self._collection_pending = False
            self._evaluation_due = False
            self._finished = False

        def _on_training_start(self) -> None:
            self._running_return = np.zeros(self.training_env.num_envs)

        def after_collection(self) -> None:
            """The trainer's steps after a collection's updates: the evaluation when due, then the progress bar."""
            if not self._collection_pending:
                return
            self._collection_pending = False
            if self._evaluation_due:
                self._evaluation_due = False
                self.evaluations.append((self.episodes, evaluate_now()))
            bar.advance(
                self.episodes - self._episodes_before_collection,
                last_eval=self.evaluations[-1][1] if self.evaluations else math.nan,
                frames=self.training_env.num_envs * int(self.model.train_freq.frequency),
                seconds=time.perf_counter() - self._collection_start,
                updates=int(self.model._n_updates),
            )

        def _on_rollout_start(self) -> None:
            self.after_collection()
            if self._last_dones is not None and not self._last_dones.all():
                # The trainer's reset_if_mid_episode: every collection starts n_envs fresh episodes, the
                # unfinished tail (its transitions stay in the buffer) is not an episode.
                self.model._last_obs = self.training_env.reset()
                self.model._last_episode_starts = np.ones(self.training_env.num_envs, dtype=bool)
                self._running_return[:] = 0.0
            self._episodes_before_collection = self.episodes
            self._collection_start = time.perf_counter()

        def _on_step(self) -> bool:
            if self._finished:
                # The run ended with the last collection's updates; SB3 stops before storing this step.
                return False
            dones, rewards = self.locals["dones"], self.locals["rewards"]
            self.frames += len(dones)
            self._running_return += rewards
            for index in np.flatnonzero(dones):  # ordered by end time, then env index, as the trainer's
                self.episode_returns.append(float(self._running_return[index]))
                self._running_return[index] = 0.0
            self.episodes += int(np.sum(dones))
            self._last_dones = np.asarray(dones).copy()
            return True

        def _on_rollout_end(self) -> None:
            new_episodes = self.episodes - self._episodes_before_collection
            self.model.gradient_steps = protocol.updates_per_episode * new_episodes
            every = protocol.eval_every
            self._finished = self.episodes >= protocol.total_episodes
            crossed = self._episodes_before_collection // every < self.episodes // every
            self._evaluation_due = crossed or self._finished
            self._collection_pending = True

    return ProjectSchedule()


# ---------------------------------------------------------------------------- one seed
@dataclass(frozen=True)
class Setting:
    """What SB3 is told of the networks: ``None`` leaves it to SB3's defaults."""

    net_arch: list[int] | None
    learning_rate: float | None


def setting_for(algo: str, setting: str, agent_cfg: dict[str, Any]) -> Setting:
    """The project's widths and learning rate (SB3 takes one for all its optimisers), or SB3's own."""
    if setting == "sb3":
        return Setting(None, None)
    rates = {agent_cfg[key] for key in ("actor_lr", "critic_lr", "alpha_lr") if key in agent_cfg}
    if len(rates) != 1:
        raise ValueError(f"conf/agent/{algo}.yaml has several learning rates {sorted(rates)}; SB3 takes one")
    return Setting([int(width) for width in agent_cfg["hidden"]], float(rates.pop()))


def build_model(algo: str, vec_env: Any, seed: int, protocol: Protocol, steps: int, setting: Setting) -> Any:
    """The SB3 model at the project's budget; its networks and learning rate as ``setting`` says."""
    from stable_baselines3 import SAC, TD3
    from stable_baselines3.common.logger import Logger
    from stable_baselines3.common.noise import NormalActionNoise

    cfg = agent_config(algo)
    networks: dict[str, Any] = {}
    if setting.net_arch is not None:
        networks["policy_kwargs"] = {"net_arch": setting.net_arch}
    if setting.learning_rate is not None:
        networks["learning_rate"] = setting.learning_rate
    common = dict(
        buffer_size=protocol.buffer_size,
        # One collection of uniform random actions and no updates: SB3 samples at random while
        # num_timesteps < learning_starts and trains once num_timesteps > learning_starts.
        learning_starts=protocol.warmup_iterations * protocol.n_envs * steps,
        batch_size=protocol.batch_size,
        tau=float(cfg["tau"]),
        gamma=float(cfg["gamma"]),
        train_freq=(steps, "step"),  # steps of the vectorised env: n_envs x max_steps frames
        gradient_steps=protocol.updates_per_episode * protocol.n_envs,  # set anew by the callback per collection
        seed=seed,
        device="cpu",
        verbose=0,
        **networks,
    )
    if algo == "td3":
        dim = vec_env.action_space.shape[0]
        noise = NormalActionNoise(np.zeros(dim), float(cfg["exploration_sigma"]) * np.ones(dim))
        model = TD3(
            "MlpPolicy",
            vec_env,
            action_noise=noise,
            policy_delay=int(cfg["policy_delay"]),
            target_policy_noise=float(cfg["policy_noise"]),
            target_noise_clip=float(cfg["noise_clip"]),
            **common,
        )
    else:
        model = SAC(
            "MlpPolicy",
            vec_env,
            ent_coef=f"auto_{float(cfg['alpha_init'])}",  # target entropy "auto": -dim(action), as the project's
            target_update_interval=int(cfg["policy_delay"]),
            **common,
        )
    # SB3 seeds env i with seed + i, so seed s's env 1 would replay seed s + 1's env 0; disjoint streams instead.
    vec_env.seed(seed * protocol.n_envs)
    # SB3's default logger makes an empty /tmp/SB3-<date> folder per run even when it writes nothing.
    model.set_logger(Logger(folder=None, output_formats=[]))
    return model


def model_label(algo: str, model: Any) -> str:
    """``sb3_td3 (400-300, lr 1e-3)``: the widths and learning rate the model was built with."""
    widths = "-".join(str(w) for w in model.policy.actor.net_arch)
    rate = np.format_float_scientific(float(model.learning_rate), trim="-", exp_digits=1)
    return f"sb3_{algo} ({widths}, lr {rate})"


def make_vec_env(env_name: str, env_cfg: dict[str, Any], n_envs: int, steps: int) -> Any:
    """``n_envs`` gymnasium envs of ``conf/env/<env_name>.yaml``: its registered id, or any other config's system.

    A ``system: gym`` config (``cheetah_param``) is its gymnasium env behind :class:`HypeRLGymEnv`, so SB3's
    episodes draw mu as the trainer's do and see ``z = [observation, params]``.
    """
    import gymnasium as gym
    from stable_baselines3.common.vec_env import DummyVecEnv

    kwargs = gym_env_kwargs(env_cfg, steps)
    if env_name not in ENV_IDS:
        system = env_cfg["system"]
        return DummyVecEnv([lambda: HypeRLGymEnv(system, **kwargs) for _ in range(n_envs)])
    register_gymnasium_envs()
    env_id = ENV_IDS[env_name]
    if GYM_IDS[env_id][0] != env_cfg["system"]:
        raise ValueError(f"{env_id} is the {GYM_IDS[env_id][0]} system, conf/env/{env_name}.yaml {env_cfg['system']}")
    return DummyVecEnv([lambda: gym.make(env_id, **kwargs) for _ in range(n_envs)])


def train_seed(env_name: str, algo: str, setting_name: str, seed: int, protocol: Protocol) -> dict[str, Any]:
    """Train and evaluate one seed; returns its CSV row."""
    import stable_baselines3

    env_cfg = env_config(env_name)
    steps = protocol.episode_steps(env_cfg["max_steps"])
    vec_env = make_vec_env(env_name, env_cfg, protocol.n_envs, steps)
    model = build_model(algo, vec_env, seed, protocol, steps, setting_for(algo, setting_name, agent_config(algo)))
    label = model_label(algo, model)
    eval_env = project_eval_env(env_cfg, seed, protocol)
    # At most ceil(total / n_envs) collections: each finishes at least n_envs episodes.
    most_frames = math.ceil(protocol.total_episodes / protocol.n_envs) * protocol.n_envs * steps
    bar = ProgressBar(total=protocol.total_episodes, initial=0, desc=f"{env_name}/{label} seed {seed}", enabled=True)
    try:
        schedule = schedule_callback(protocol, lambda: float(evaluate_model(model, eval_env, seed).mean()), bar)
        start = time.perf_counter()
        model.learn(total_timesteps=most_frames, callback=schedule)
        schedule.after_collection()  # the last collection's, when SB3's loop ended by itself
        seconds = time.perf_counter() - start
    finally:
        bar.close()
    vec_env.close()
    evaluations = np.array([value for _, value in schedule.evaluations])
    returns = np.array(schedule.episode_returns)
    train = returns[protocol.warmup_episodes :]  # the report's training score: episodes after the warm-up
    return {
        "env": env_name,
        "agent": label,
        "setting": setting_name,
        "seed": seed,
        "final_eval_return": float(evaluations[-1]),
        "seconds": round(seconds, 3),
        "cpu": machine_record()["cpu"],
        "algo": algo,
        "total_episodes": protocol.total_episodes,
        "max_steps": steps,
        "episodes": schedule.episodes,
        "frames": schedule.frames,
        "updates": int(model._n_updates),
        "train_return": float(train.mean()) if train.size else math.nan,
        "eval_return": float(evaluations.mean()),
        "evaluations": len(evaluations),
        "sb3_version": stable_baselines3.__version__,
        "torch_threads": torch.get_num_threads(),
    }


# ---------------------------------------------------------------------------- the CSV and the table
def read_rows(path: Path) -> list[dict[str, str]]:
    if not path.exists():
        return []
    with open(path, newline="") as fh:
        reader = csv.DictReader(fh)
        if reader.fieldnames != CSV_COLUMNS:
            raise ConfigError(
                f"{path} has other columns than this script writes ({reader.fieldnames}); use another --out"
            )
        return [row for row in reader if row.get("torch_threads")]  # a torn last line is no row


def append_row(path: Path, row: dict[str, Any]) -> None:
    new = not path.exists()
    with open(path, "a", newline="") as fh:
        writer = csv.DictWriter(fh, fieldnames=CSV_COLUMNS)
        if new:
            writer.writeheader()
        writer.writerow(row)
        fh.flush()
        os.fsync(fh.fileno())


def run_key(row: dict[str, Any]) -> tuple[str, ...]:
    return tuple(str(row[column]) for column in RUN_KEY)


def _mean_std(values: np.ndarray) -> str:
    return f"{values.mean():.2f} ± {values.std():.2f}"  # std over seeds with ddof=0, as the report's


def table_row(rows: Sequence[dict[str, str]]) -> str:
    """The markdown row of one agent's seeds, the report's statistics (no interval below 3 seeds)."""
    from hyperrl.report.statistics import MIN_SEEDS, iqm, iqm_with_interval
    from hyperrl.report.tables import FEW_SEEDS

    first = rows[0]
    final = np.array([float(r["final_eval_return"]) for r in rows])
    key = f"{first['env']}/{PROTOCOL}/{first['agent']}"  # the report's bootstrap key
    if np.isfinite(final).sum() >= MIN_SEEDS:
        point, low, high = iqm_with_interval(final, key=key)
        final_iqm = f"{point:.2f} [{low:.2f}, {high:.2f}]"
    else:
        final_iqm = f"{iqm(final):.2f} ({FEW_SEEDS})"
    rate = first["agent"].rsplit("lr ", 1)[-1].rstrip(")")
    return (
        f"| {first['agent']} | {len(rows)} | {rate} / {rate} "
        f"| {_mean_std(np.array([float(r['train_return']) for r in rows]))} "
        f"| {_mean_std(np.array([float(r['eval_return']) for r in rows]))} "
        f"| {_mean_std(final)} | {final_iqm} |"
    )


TABLE_HEADER = (
    "| agent | seeds | lr actor / critic | train (mean ± std) | eval (mean ± std) | final eval (mean ± std) "
    "| final IQM [95% CI] |\n|---|---|---|---|---|---|---|"
)


# ---------------------------------------------------------------------------- the command
def _seed(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"not an integer: {text!r}") from None
    if value < 0:
        raise argparse.ArgumentTypeError(f"seeds are >= 0, got {value}")
    return value


def _positive(text: str) -> int:
    value = _seed(text)
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def parse_args(argv: Sequence[str] | None) -> argparse.Namespace:
    default_episodes = quick_protocol().total_episodes
    parser = OneLineArgumentParser(prog="sb3_peer.py", description=__doc__.splitlines()[0])
    envs = sorted(p.stem for p in (CONF / "env").glob("*.yaml"))
    parser.add_argument("--env", default="gyre_param", choices=envs, help="conf/env name")
    parser.add_argument("--algo", default="td3", choices=ALGOS)
    parser.add_argument(
        "--setting", default="project", choices=SETTINGS, help="project: 256-256, lr 3e-4; sb3: SB3's own defaults"
    )
    parser.add_argument("--seeds", type=_seed, nargs="+", default=[0, 1, 2, 3, 4])
    parser.add_argument("--out", type=Path, required=True, help=f"folder of {CSV_NAME}")
    parser.add_argument(
        "--study", default=None,
        help="conf/study name whose protocol keys set the budget (gym_cheetah: 100 episodes, 250 updates each)",
    )  # fmt: skip
    parser.add_argument(
        "--total-episodes", type=_positive, default=None,
        help=f"training episodes, warm-up included (default: the {PROTOCOL} protocol's {default_episodes}, or the "
        "study's)",
    )  # fmt: skip
    parser.add_argument(
        "--max-steps", type=_positive, default=None, help="shorter episodes than the env's (smoke tests only)"
    )
    parser.add_argument("--threads", type=_positive, default=1, help="torch.set_num_threads (default 1, as train.py)")
    add_overwrite_option(parser)
    args = parser.parse_args(argv)
    if len(set(args.seeds)) != len(args.seeds):
        parser.error(f"--seeds: a seed is given twice: {args.seeds}")
    return args


def main(argv: Sequence[str] | None = None) -> int:
    args = parse_args(argv)
    try:
        import stable_baselines3  # noqa: F401
    except ImportError:
        fail(INSTALL_SB3)
    try:
        import rliable  # noqa: F401
    except ImportError:
        fail("the table's IQM needs rliable: pip install -e '.[report]'")
    try:
        protocol = quick_protocol(args.total_episodes, args.max_steps, args.study)
    except ConfigError as err:
        fail(str(err))
    steps = protocol.episode_steps(env_config(args.env)["max_steps"])
    try:
        protocol.validate(episode_steps=steps, policy_delay=agent_config(args.algo).get("policy_delay"))
    except ConfigError as err:
        fail(f"the budget (--total-episodes {args.total_episodes}, --max-steps {args.max_steps}): {err}")
    try:
        check_outputs(args.out, OUTPUTS, {}, args.overwrite)
        csv_path = args.out / CSV_NAME
        done = {(*run_key(row), row["seed"]): row for row in read_rows(csv_path)}
    except ConfigError as err:
        fail(str(err))
    torch.set_num_threads(args.threads)
    args.out.mkdir(parents=True, exist_ok=True)
    key = run_key(
        {
            "env": args.env,
            "algo": args.algo,
            "setting": args.setting,
            "total_episodes": protocol.total_episodes,
            "max_steps": steps,
        }
    )
    rows = []
    for seed in args.seeds:
        row = done.get((*key, str(seed)))
        if row is not None:
            print(f"seed {seed}: in {csv_path} already (final eval {float(row['final_eval_return']):.2f}), skipped")
        else:
            row = train_seed(args.env, args.algo, args.setting, seed, protocol)
            append_row(csv_path, row)
            print(
                f"seed {seed}: final eval {row['final_eval_return']:.2f} after {row['episodes']} episodes, "
                f"{row['frames']} frames, {row['updates']} updates, {row['seconds']:.0f} s"
            )
        rows.append(row)
    record_outputs(args.out)
    budget = f"protocol {PROTOCOL}" + (f" under study {args.study}" if args.study else "")
    print(f"\n{args.env} ({budget}, {protocol.total_episodes} training episodes), {csv_path}:\n")
    print(TABLE_HEADER)
    print(table_row(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""The DAgger loop (:mod:`hyperrl.agents.dagger`): imitation of the system's MPC, in a run folder, with exact resume.

:func:`train_by_imitation` is what :func:`hyperrl.training.train.train` runs for a DAgger agent, after the same
checks, resume decision and folder lock as every run. Read it top to bottom: build the pieces
(:func:`build_pieces`, restoring a checkpoint), then repeat DAgger's iteration ``i``:

1. :func:`collect`: ``n_envs`` episodes of the mixture ``pi_i`` from a reset, through the real env, each visited
   state labelled by the teacher (:class:`MPCTeacher`), with ``beta_i = beta_decay^(i-1)``;
2. :func:`store`: the labelled states (observation, params, teacher action) join the aggregated data set, a
   TorchRL replay buffer of ``buffer_size`` states;
3. :func:`fit_policy`: ``updates_per_episode`` Adam steps of the regression per new episode, on batches of
   ``batch_size`` sampled from the buffer;
4. :func:`~hyperrl.training.run.evaluate_when_due`, the episodes' rows, :func:`save_checkpoint`.

DAgger has no random warm-up: its first iteration is the teacher's (``beta_1 = 1``), so ``warmup_episodes`` is
not used. The run writes what every run writes (``config.yaml``, ``metrics.csv`` with a row per training episode,
its ``actor_loss`` the iteration's mean regression loss, ``actor.pt``, ``checkpoint.pt``, ``summary.json``), so
evaluation, reports, planners and robustness read it unchanged. What the labels cost goes to ``summary.json``:
``teacher_cpu_seconds`` (this process's CPU time inside the planner), ``teacher_labels`` (states labelled),
``teacher_plans`` (states planned at) and ``teacher_settings``. ``frames`` counts the steps that belong to an episode.
"""

from __future__ import annotations

import logging
import math
import time
from dataclasses import asdict, dataclass
from typing import Any

import torch
from tensordict import TensorDictBase
from tensordict.nn import TensorDictModule
from torchrl.data import TensorDictReplayBuffer

from hyperrl.agents.config import AgentConfig
from hyperrl.agents.dagger import TEACHER_ACTION, DaggerAgent, mix, mixture_weight
from hyperrl.control.core import drive, mpc_settings
from hyperrl.control.models import PlanningModel, planning_model
from hyperrl.control.planners import PlannerSettings, plan
from hyperrl.envs import ParametricEnv
from hyperrl.envs.rollouts import rollout_returns
from hyperrl.nets.precision import precision_scope
from hyperrl.training.collection import make_replay_buffer
from hyperrl.training.persistence import NewEpisodes, Progress, episode_rows, write_summary
from hyperrl.training.run import (
    RunPieces,
    TrainingRun,
    close_logs,
    evaluate_when_due,
    log_rows,
    open_logs,
    open_run_folder,
    restore_torch_rng,
    restore_training_state,
    save_run_state,
    show_progress,
)

__all__ = ["MPCTeacher", "Pieces", "train_by_imitation", "build_pieces", "collect", "store", "fit_policy"]

logger = logging.getLogger(__name__)

STORED_KEYS = ("observation", "params", TEACHER_ACTION)  # what a labelled state is in the aggregated data set


@dataclass
class MPCTeacher:
    """The library's MPC as DAgger's expert: at any state, the first action of the plan made there.

    The planner (:func:`hyperrl.control.planners.plan`) through the system's planning model, with the system's
    MPC settings (``teacher_horizon``, ``teacher_iterations``, ``teacher_replan_every`` override them). As the MPC
    does, it plans every ``replan_every`` steps and follows its plan in between, so every visited state's label is
    the action the MPC takes there (``teacher_replan_every: 1`` plans at every state, at ``replan_every`` times the
    cost). Each plan is warm-started from the row's previous plan shifted by the steps since, as
    :func:`hyperrl.control.mpc` does, and its horizon is cut at the episode's end: no return
    depends on the actions past ``max_steps`` (the planner counts no reward there), so the cut only saves their
    samples, 138 of the gyre's 150 steps under ``protocol=smoke`` (the sampler's draws follow the plan's length,
    so the labels are the same planner's, not bit for bit ``mpc``'s). ``cpu_seconds``, ``labels`` and ``plans`` count
    the cost: this process's CPU time inside the planner, the states labelled, and those planned at.

    Example:
        >>> import torch
        >>> from hyperrl.agents import AGENTS
        >>> from hyperrl.envs import GyreEnv
        >>> env = GyreEnv(batch_size=[2], seed=0, max_steps=6)
        >>> td = env.reset()
        >>> teacher = MPCTeacher.for_env(env, AGENTS["dagger"], torch.Generator().manual_seed(0))
        >>> plans = teacher.first_plans(env)
        >>> action, plans = teacher.label(env.state, 0, plans, td["params"], torch.tensor([True, False]))
        >>> action.shape, action[1].tolist(), teacher.labels  # the second row's episode is over: not planned
        (torch.Size([2, 2]), [0.0, 0.0], 1)
        >>> teacher.settings.replan_every, teacher.plans  # the gyre's MPC plans every 5 steps
        (5, 1)
        >>> plans.shape  # the next step's warm starts: shifted, cut to the 5 steps left
        torch.Size([2, 5, 2])
    """

    model: PlanningModel
    settings: PlannerSettings
    generator: torch.Generator
    cpu_seconds: float = 0.0
    labels: int = 0
    plans: int = 0

    @classmethod
    def for_env(cls, env: ParametricEnv, config: AgentConfig, generator: torch.Generator) -> MPCTeacher:
        settings = mpc_settings(
            env, horizon=config.teacher_horizon, iterations=config.teacher_iterations,
            replan_every=config.teacher_replan_every,
        )  # fmt: skip
        return cls(planning_model(env), settings, generator)

    def horizon(self, step: int) -> int:
        """The plan's length at episode step ``step``: the settings' horizon, cut at the episode's end."""
        return max(1, min(self.settings.horizon, self.model.max_steps - step))

    def first_plans(self, env: ParametricEnv) -> torch.Tensor:
        """The warm start of new episodes: zero plans ``(n_envs, horizon(0), action_dim)``, as ``mpc`` starts."""
        return torch.zeros(env.n_envs, self.horizon(0), env.action_dim, dtype=env.dtype, device=env.device)

    def label(
        self, state: torch.Tensor, step: int, plans: torch.Tensor, params: torch.Tensor, running: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor]:
        """The teacher's actions ``(B, d)`` at the rows' states at step ``step``, and the next step's warm starts.

        At a step of the MPC's schedule (``step % replan_every == 0``) it plans for the ``running`` rows, in one
        call (they share the step; the planner takes one step index for the whole batch); in between, the label is
        the plan's next action. Rows not ``running`` get zeros.
        """
        rows = torch.nonzero(running).squeeze(-1)
        if rows.numel() and step % self.settings.replan_every == 0:
            start = time.process_time()
            plans = plans.clone()
            plans[rows] = plan(self.model, state[rows], step, plans[rows], params[rows], self.settings, self.generator)
            self.cpu_seconds += time.process_time() - start
            self.plans += rows.numel()
        self.labels += rows.numel()
        action = torch.where(running[:, None], plans[:, 0], torch.zeros_like(plans[:, 0]))
        # Warm start: shift by one step, repeating the last action, and cut to the next step's horizon.
        shifted = torch.cat((plans[:, 1:], plans[:, -1:]), dim=1)[:, : self.horizon(step + 1)]
        return action, shifted.detach()

    def state_dict(self) -> dict[str, Any]:
        """The cost counters (the generator's state is checkpointed with the run's RNG states)."""
        return {"cpu_seconds": self.cpu_seconds, "labels": self.labels, "plans": self.plans}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.cpu_seconds, self.labels = float(state["cpu_seconds"]), int(state["labels"])
        self.plans = int(state.get("plans", self.labels))  # a checkpoint from before the count planned every state

    def summary(self) -> dict[str, Any]:
        """The entries of ``summary.json`` that say what the labels cost, and which teacher gave them."""
        return {
            "teacher_cpu_seconds": round(self.cpu_seconds, 3),
            "teacher_labels": self.labels,
            "teacher_plans": self.plans,
            "teacher_settings": asdict(self.settings),
        }


@dataclass
class Pieces(RunPieces):
    """The run's pieces, the aggregated data set and the teacher (whose generator also tosses the coins)."""

    buffer: TensorDictReplayBuffer
    teacher: MPCTeacher


def train_by_imitation(
    run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv, agent: DaggerAgent, checkpoint: dict[str, Any] | None
) -> dict[str, Any]:
    """Train a DAgger agent: iterations of ``n_envs`` labelled episodes until ``total_episodes`` have ended."""
    pieces = build_pieces(run, env, eval_env, agent, checkpoint)
    progress, protocol, teacher = pieces.progress, run.protocol, pieces.teacher
    start = time.perf_counter() - progress.seconds
    try:
        while progress.episodes < protocol.total_episodes:
            iteration_start = time.perf_counter()
            progress.iteration += 1
            beta = mixture_weight(agent.config.beta_decay, progress.iteration)
            rollout = collect(env, agent.actor, teacher, beta)
            episodes = store(pieces, rollout)
            loss = fit_policy(run, pieces, episodes.count)
            evaluation = evaluate_when_due(eval_env, agent.actor, run.eval_seed, progress, protocol, episodes)
            progress.seconds = time.perf_counter() - start
            log_rows(pieces, episode_rows(episodes, (None, loss), evaluation, progress))
            logger.info(
                "iteration %d: beta %.3g, %d states in the data set, teacher %.1f CPU s for %d labels so far",
                progress.iteration, beta, len(pieces.buffer), teacher.cpu_seconds, teacher.labels,
            )  # fmt: skip
            final = progress.episodes >= protocol.total_episodes
            if progress.iteration % protocol.checkpoint_every == 0 or final:
                save_checkpoint(run, pieces)
            show_progress(pieces, episodes.count, int(episodes.lengths.sum()), time.perf_counter() - iteration_start)
    finally:
        close_logs(pieces)
    return write_summary(
        run.run_dir, env=run.config["env"].get("name"), agent=run.agent_name, seed=run.seed, progress=progress,
        protocol=protocol, **teacher.summary(),
    )  # fmt: skip


def build_pieces(
    run: TrainingRun, env: ParametricEnv, eval_env: ParametricEnv, agent: DaggerAgent, checkpoint: dict[str, Any] | None
) -> Pieces:
    """Write the config, build the optimiser, the buffer and the teacher, or restore all of them from the checkpoint.

    The loop's generator (the teacher's samples and the mixture's coins) is seeded from torch's generator, which
    :func:`~hyperrl.training.train.build_envs_and_agent` seeded with the run's seed: not with that seed itself,
    which the env's generator already draws from. A resumed run takes the networks, the optimiser's state, the
    buffer, the teacher's counters and every RNG state of its checkpoint, and so continues exactly.
    """
    protocol = run.protocol
    wandb = open_run_folder(run, checkpoint)
    optimizers = agent.optimizers()
    buffer = make_replay_buffer(protocol.buffer_size, protocol.batch_size, run.device)
    generator = torch.Generator(device=run.device)
    teacher = MPCTeacher.for_env(env, agent.config, generator)
    if checkpoint is None:
        progress = Progress()
        generator.manual_seed(int(torch.randint(0, 2**62, (), dtype=torch.int64)))
    else:
        progress = restore_training_state(checkpoint, agent, optimizers)
        buffer.load_state_dict(checkpoint["buffer"]["replay"])
        teacher.load_state_dict(checkpoint["buffer"]["teacher"])
        generator.set_state(checkpoint["rng"]["dagger"].cpu())
        restore_torch_rng(checkpoint["rng"], run.device)
        env.set_rng_state(checkpoint["rng"]["env"])
    metrics, bar = open_logs(run, eval_env, progress, wandb, resumed=checkpoint is not None)
    return Pieces(
        env=env, eval_env=eval_env, agent=agent, optimizers=optimizers, progress=progress, metrics=metrics,
        wandb=wandb, bar=bar, buffer=buffer, teacher=teacher,
    )  # fmt: skip


# ---------------------------------------------------------------------------- the steps of an iteration
def collect(env: ParametricEnv, actor: TensorDictModule, teacher: MPCTeacher, beta: float) -> TensorDictBase:
    """``n_envs`` episodes of the mixture policy from ``env.reset()``; every visited state labelled by the teacher.

    At each step the teacher plans for the rows still in their episode (one batched call: they all started at
    step 0), the learner acts on every row, and a coin per row picks whose action the env steps with
    (:func:`~hyperrl.agents.dagger.mix`). Returns the rollout ``(n_envs, max_steps)`` with ``env.rollout``'s
    keys and :data:`~hyperrl.agents.dagger.TEACHER_ACTION`; a row is not reset when its episode ends, and its
    later steps are neither labelled nor stored (:func:`store` keeps each row's first episode).
    """
    n = env.n_envs
    td = env.reset()
    params = td["params"].reshape(n, env.params_dim).to(env.dtype)
    plans = teacher.first_plans(env)
    finished = torch.zeros(n, dtype=torch.bool, device=env.device)
    labels = []

    def act(current: TensorDictBase, step: int) -> torch.Tensor:
        nonlocal plans, finished
        if step:
            finished = finished | current["done"].reshape(n)
        state = env.state.reshape(n, env.state_dim)
        teacher_action, plans = teacher.label(state, step, plans, params, ~finished)
        with torch.no_grad():
            learner_action = actor(current.select(*actor.in_keys))["action"].reshape(n, env.action_dim)
        labels.append(teacher_action)
        return mix(teacher_action, learner_action.to(teacher_action.dtype), beta, teacher.generator)

    rollout, _ = drive(env, td, act, steps=env.max_steps)
    rollout[TEACHER_ACTION] = torch.stack(labels, dim=1).reshape(*rollout.shape, env.action_dim)
    return rollout


def store(pieces: Pieces, rollout: TensorDictBase) -> NewEpisodes:
    """Add each row's first episode, labelled, to the aggregated data set; count it and sum up its episodes."""
    progress = pieces.progress
    done = rollout["next", "done"].squeeze(-1).int()
    in_episode = (torch.cumsum(done, dim=-1) - done) == 0  # up to and including the step that ended it
    pieces.buffer.extend(rollout[in_episode].select(*STORED_KEYS))
    totals = rollout_returns(rollout)
    lengths = totals["length"]
    episodes = NewEpisodes(
        torch.stack([totals["return"], totals["state_cost"], totals["action_cost"]], dim=-1), lengths,
        first=progress.episodes, frames_before=progress.frames,
    )  # fmt: skip
    progress.frames += int(lengths.sum())
    progress.episodes += episodes.count
    return episodes


def fit_policy(run: TrainingRun, pieces: Pieces, new_episodes: int) -> float | None:
    """``updates_per_episode`` regression steps per new episode, once the data set holds a batch; the mean loss.

    Returns ``None`` without updates. A loss that is not finite stops the run.
    """
    progress, protocol = pieces.progress, run.protocol
    if len(pieces.buffer) < protocol.batch_size or not new_episodes:
        return None
    (optimizer,) = pieces.optimizers
    losses = []
    for _ in range(protocol.updates_per_episode * new_episodes):
        with precision_scope(run.precision, run.device.type):
            losses.append(pieces.agent.update(optimizer, pieces.buffer.sample()))
        progress.updates += 1
    loss = float(torch.stack(losses).mean())
    if not math.isfinite(loss):
        raise FloatingPointError(f"the imitation loss became {loss} at update {progress.updates}")
    return loss


def save_checkpoint(run: TrainingRun, pieces: Pieces) -> None:
    """``actor.pt``, then ``checkpoint.pt``: the data set, the teacher's counters and the loop's generator too."""
    save_run_state(
        run, pieces, {"replay": pieces.buffer.state_dict(), "teacher": pieces.teacher.state_dict()},
        rng={"env": pieces.env.get_rng_state(), "dagger": pieces.teacher.generator.get_state()},
    )  # fmt: skip

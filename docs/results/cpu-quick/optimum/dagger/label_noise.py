"""How noisy are DAgger's labels? ``python docs/results/cpu-quick/optimum/dagger/label_noise.py [RUN]``.

A regression on labels that vary at a fixed state cannot fit them better than their variance: its loss has a
floor. This measures that floor for the gyre's teacher. The run's learner (``RUN``, default the committed
``dagger`` seed 0) drives ``--episodes`` gyre episodes for ``--steps`` steps, and two teachers label every state
it visits, exactly as the training loop labels them (:class:`~hyperrl.training.imitation_loop.MPCTeacher`: the
MPC's own schedule and warm starts), each with its own sampling generator. Printed, per action coordinate
averaged as the regression's mean-squared loss is:

- ``floor``: half the mean squared difference of the two teachers' labels, the variance of a label at a state
  (the loss of the best possible regressor);
- ``learner``: the learner's mean squared distance to the first teacher's labels at the same states;
- how often the two labels point more than 90 degrees apart (a teacher that could go either way).

It writes nothing. About 4 CPU-minutes for the defaults (16 episodes, 100 steps, 2 x 320 plans).
"""

from __future__ import annotations

import argparse
import math
from pathlib import Path

import torch

from hyperrl.agents import AGENTS
from hyperrl.agents.policy import load_policy
from hyperrl.control.core import drive
from hyperrl.envs.factory import make_env
from hyperrl.training.imitation_loop import MPCTeacher

RUN = Path(__file__).resolve().parent / "runs" / "gyre_param" / "dagger" / "seed0"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", nargs="?", default=str(RUN), help="a gyre run folder of a dagger agent")
    parser.add_argument("--episodes", type=int, default=16)
    parser.add_argument("--steps", type=int, default=100)
    parser.add_argument("--seed", type=int, default=7)
    args = parser.parse_args()
    torch.set_num_threads(1)
    actor = load_policy(args.run)
    env = make_env(actor.record["env"], batch_size=args.episodes, seed=args.seed)
    teachers = [MPCTeacher.for_env(env, AGENTS["dagger"], torch.Generator().manual_seed(args.seed + k)) for k in (1, 2)]
    td = env.reset()
    params = td["params"].to(env.dtype)
    plans = [t.first_plans(env) for t in teachers]
    running = torch.ones(args.episodes, dtype=torch.bool)
    records = []

    def act(current, step: int) -> torch.Tensor:
        nonlocal running
        if step:
            running = running & ~current["done"].reshape(-1)
        labels = []
        for k, teacher in enumerate(teachers):
            label, plans[k] = teacher.label(env.state, step, plans[k], params, running)
            labels.append(label)
        with torch.no_grad():
            action = actor(current.select(*actor.in_keys))["action"]
        records.append((running.clone(), *labels, action))
        return action

    drive(env, td, act, steps=args.steps)
    mask = torch.stack([r[0] for r in records])
    first, second, learner = (torch.stack([r[k] for r in records])[mask] for k in (1, 2, 3))
    floor = 0.5 * (first - second).pow(2).mean()
    fit = (learner - first).pow(2).mean()
    cosine = torch.nn.functional.cosine_similarity(first, second, dim=-1)
    print(f"{mask.sum().item()} labelled states ({args.episodes} episodes, {args.steps} steps, "
          f"{sum(t.plans for t in teachers)} plans in {sum(t.cpu_seconds for t in teachers):.0f} CPU s)")  # fmt: skip
    print(f"label variance (the regression's floor): {floor:.4f}")
    print(f"learner's squared distance to the labels: {fit:.4f}")
    print(
        f"labels more than 90 degrees apart: {(cosine < 0).float().mean():.1%}; "
        f"median angle between them: {math.degrees(float(cosine.clamp(-1, 1).acos().median())):.0f} degrees"
    )


if __name__ == "__main__":
    main()

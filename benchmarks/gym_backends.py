"""Frames per second of the ways to batch gymnasium envs behind TorchRL: the choice behind ``GymParamEnv``.

Each backend runs random-action rollouts of ``--steps`` steps in ``--n-envs`` envs through TorchRL's
``env.rollout`` (what the collector and the evaluations do), best of ``--repeats``:

- ``gym_param``: :class:`hyperrl.envs.gym_param.GymParamEnv`, one gymnasium instance per row in a
  ``gymnasium.vector.SyncVectorEnv`` with autoreset off, parameters applied at each reset;
- ``torchrl_serial``: TorchRL's ``SerialEnv`` of ``GymEnv`` (one process);
- ``torchrl_parallel``: TorchRL's ``ParallelEnv`` of 2 workers, each a ``SerialEnv`` of half the envs;
- ``torchrl_vector``: TorchRL's ``GymEnv(num_envs=n)`` (gymnasium's ``AsyncVectorEnv``, a process per env).

The TorchRL backends run the env with its default physics (no parameters): they are an upper bound of
what they would reach with them.

    python benchmarks/gym_backends.py                       # Pendulum-v1
    python benchmarks/gym_backends.py --env-id HalfCheetah-v5 --steps 100
"""

from __future__ import annotations

import argparse
import logging
import time
from collections.abc import Callable
from functools import partial

import torch
from torchrl.envs import EnvBase, ParallelEnv, SerialEnv
from torchrl.envs.libs.gym import GymEnv

from hyperrl.envs.gym_param import GymParamEnv

log = logging.getLogger("gym_backends")

PARAMETERS = {
    "Pendulum-v1": {"m": {"range": [0.5, 2.0], "attribute": "m"}, "l": {"range": [0.5, 2.0], "attribute": "l"}},
    "HalfCheetah-v5": {
        "torso_mass": {"range": [0.5, 2.0], "scale": "model.body_mass[torso]"},
        "friction": {"range": [0.5, 1.5], "scale": "model.geom_friction[*][0]"},
    },
}


def frames_per_second(make: Callable[[], EnvBase], n_envs: int, steps: int, repeats: int) -> float:
    env = make()
    env.set_seed(0)
    env.rollout(5, break_when_any_done=False)  # warm-up: first resets, worker start-up
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        env.rollout(steps, break_when_any_done=False)
        best = min(best, time.perf_counter() - start)
    env.close()
    return n_envs * steps / best


def main() -> None:
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--env-id", default="Pendulum-v1", choices=sorted(PARAMETERS))
    parser.add_argument("--n-envs", type=int, default=10)
    parser.add_argument("--steps", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument(
        "--backends", nargs="+", default=["gym_param", "torchrl_serial", "torchrl_parallel", "torchrl_vector"]
    )
    args = parser.parse_args()
    torch.set_num_threads(1)
    n, env_id = args.n_envs, args.env_id
    one = partial(GymEnv, env_id)
    backends: dict[str, Callable[[], EnvBase]] = {
        "gym_param": lambda: GymParamEnv(
            env_id=env_id, parameters=PARAMETERS[env_id], max_steps=args.steps, batch_size=[n], seed=0
        ),
        "torchrl_serial": lambda: SerialEnv(n, one),
        "torchrl_parallel": lambda: ParallelEnv(2, partial(SerialEnv, n // 2, one)),
        "torchrl_vector": lambda: GymEnv(env_id, num_envs=n),
    }
    for name in args.backends:
        fps = frames_per_second(backends[name], n, args.steps, args.repeats)
        log.info("%s %s n_envs=%d: %.0f frames/s", env_id, name, n, fps)


if __name__ == "__main__":
    main()

"""What one call of the DAgger teacher's planner costs per batch size: ``python .../dagger/plan_cost.py ks``.

    python docs/results/cpu-quick/optimum/dagger/plan_cost.py SYSTEM [--rows 10 20 50] [--repeats 3]

SYSTEM is a registered system (``ks``, ``gyre``) or the import path of a ParametricEnv subclass. For each number
of rows it resets that many instances of the system (seed 0) and times, in process CPU-seconds, ``repeats``
calls of :func:`hyperrl.control.planners.plan` from the first state with the system's MPC settings and a zero warm
start, as :class:`~hyperrl.training.imitation_loop.MPCTeacher` calls it; it prints the median. One torch thread.
A call whose cost barely grows with its rows makes more episodes per DAgger iteration cheaper per label.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from hyperrl.control.core import mpc_settings
from hyperrl.control.models import planning_model
from hyperrl.control.planners import plan
from hyperrl.envs import resolve_system


def seconds_per_call(system: str, rows: int, repeats: int) -> float:
    """The median CPU-seconds of ``repeats`` plan calls for ``rows`` instances of ``system`` at its first step."""
    env = resolve_system(system)(batch_size=[rows], seed=0)
    td = env.reset()
    model, settings = planning_model(env), mpc_settings(env)
    warm = torch.zeros(rows, settings.horizon, env.action_dim, dtype=env.dtype)
    state, params = env.state.reshape(rows, env.state_dim), td["params"].reshape(rows, -1)
    generator = torch.Generator().manual_seed(0)
    times = []
    for _ in range(repeats):
        start = time.process_time()
        plan(model, state, 0, warm, params, settings, generator)
        times.append(time.process_time() - start)
    return float(np.median(times))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("system")
    parser.add_argument("--rows", type=int, nargs="+", default=[10, 20, 50])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    torch.set_num_threads(1)
    for rows in args.rows:
        print(f"{args.system}: {rows} rows, {seconds_per_call(args.system, rows, args.repeats):.2f} CPU s a plan call")


if __name__ == "__main__":
    main()

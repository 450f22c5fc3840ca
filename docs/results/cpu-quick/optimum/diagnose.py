"""Why the learned gyre policies cost more than MPC: ``python docs/results/cpu-quick/optimum/diagnose.py``.

On the 32 shared instances of ``optimal-control/gyre_param/`` (seed 123456), for every controller:

- ``reach.csv`` / ``reach.md``, from the committed ``oc_episodes.csv`` of the main study and the SHAC study (every
  seed): the reach rate, the steps to reach, and the cost split between the episodes that reach the goal and
  those that run all 800 steps without entering it;
- ``failures.csv``: the committed actors and MPC rolled out again on those instances, each episode that never
  reaches the goal classified by where its second half is spent (:func:`classify`), its returns checked against
  the committed ones;
- ``trajectories.png``: the worst instances (the most learned episodes that fail), each learned policy's path
  beside MPC's, over the flow at the episode's start.

Runs on one torch thread in about two minutes on a 2-core CPU (MPC's 32 episodes are most of it).
"""

from __future__ import annotations

import argparse
import csv
import logging
import math
from collections import defaultdict
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import torch  # noqa: E402

from hyperrl.common.files import save_figure  # noqa: E402
from hyperrl.common.machine import machine_record  # noqa: E402
from hyperrl.control.core import mpc, policy_rollout, replay, start_state  # noqa: E402
from hyperrl.control.gap import find_policy_runs  # noqa: E402
from hyperrl.control.planners import PlannerSettings  # noqa: E402
from hyperrl.dynamics.gyre import DOMAIN, double_gyre_velocity  # noqa: E402
from hyperrl.envs import make_env  # noqa: E402
from hyperrl.envs.rollouts import rollout_returns  # noqa: E402

HERE = Path(__file__).resolve().parent
QUICK = HERE.parent
GAPS = {  # the committed optimality gaps, and the runs whose actors they rolled out
    QUICK / "optimal-control" / "gyre_param": QUICK / "runs" / "gyre_param",
    QUICK / "shac" / "optimal-control" / "gyre_param": QUICK / "shac" / "runs" / "gyre_param",
}
LEARNED = ("hyperl_shac", "shac", "hyperl", "hyperl_sac", "sac", "td3")  # the figure's columns
REFERENCES = ("mpc", "open_loop", "random", "zero")
NEAR_GOAL = 0.2  # about three goal radii (sqrt(0.005) = 0.071)
GYRE_CENTRES = ((0.5, 0.5), (1.5, 0.5))  # of the steady double gyre; eps = 0.25 moves them by under 0.15
log = logging.getLogger("diagnose")


# ---------------------------------------------------------------------------- the committed episodes
def committed_episodes() -> tuple[list[dict], dict]:
    """Every row of both ``oc_episodes.csv`` (references once), and the gap's meta (instances, MPC settings)."""
    import json

    rows, seen_references = [], set()
    meta = json.loads((next(iter(GAPS)) / "oc_gap.json").read_text())
    for folder in GAPS:
        with open(folder / "oc_episodes.csv", newline="") as fh:
            for row in csv.DictReader(fh):
                if row["agent"] in REFERENCES:
                    if (row["agent"], row["instance"]) in seen_references:
                        continue
                    seen_references.add((row["agent"], row["instance"]))
                rows.append(row)
    return rows, meta


def reach_table(rows: list[dict], max_steps: int) -> list[dict]:
    """Per controller: reach rate (mean and spread over seeds), steps to reach, and where the cost comes from.

    An episode reaches the goal when it ends before ``max_steps`` (the gyre has no other early end).
    """
    by_agent: dict[str, list[dict]] = defaultdict(list)
    for row in rows:
        by_agent[row["agent"]].append(row)
    mpc_cost = {int(r["instance"]): -float(r["return"]) for r in by_agent["mpc"]}
    table = []
    for agent, episodes in by_agent.items():
        length = np.array([int(r["length"]) for r in episodes])
        cost = -np.array([float(r["return"]) for r in episodes])
        reached = length < max_steps
        per_seed = defaultdict(list)
        for r, hit in zip(episodes, reached, strict=True):
            per_seed[r["seed"]].append(hit)
        seed_rates = np.array([np.mean(v) for v in per_seed.values()])
        mpc_same = np.array([mpc_cost[int(r["instance"])] for r in episodes])
        table.append(
            {
                "controller": agent,
                "seeds": len(per_seed) if agent not in REFERENCES else 0,
                "episodes": len(episodes),
                "reach_rate": float(reached.mean()),
                "reach_rate_seed_std": float(seed_rates.std()) if len(seed_rates) > 1 else 0.0,
                "median_steps_to_reach": float(np.median(length[reached])) if reached.any() else math.nan,
                "mean_cost": float(cost.mean()),
                "mean_cost_reaching": float(cost[reached].mean()) if reached.any() else math.nan,
                "mean_cost_failing": float(cost[~reached].mean()) if (~reached).any() else math.nan,
                # the reaching episodes' cost against MPC's on the same instances: how fast when it gets there
                "reaching_cost_over_mpc": (
                    float(cost[reached].sum() / mpc_same[reached].sum()) if reached.any() else math.nan
                ),
                "cost_share_failing": float(cost[~reached].sum() / cost.sum()),
            }
        )
    return sorted(table, key=lambda r: (-r["reach_rate"], r["mean_cost"]))


# ---------------------------------------------------------------------------- rollouts and their classes
def positions_until_done(rollout) -> tuple[np.ndarray, np.ndarray]:
    """``(episodes, T + 1, 2)`` positions, start included, and each episode's length (its first done)."""
    start = rollout["observation"][:, :1, :2]
    path = torch.cat((start, rollout["next", "observation"][..., :2]), dim=1)
    return path.numpy(), rollout_returns(rollout)["length"].numpy()


def winding(path: np.ndarray, centre: np.ndarray) -> float:
    """Signed turns of ``path`` ``(T, 2)`` around ``centre``."""
    angle = np.unwrap(np.arctan2(path[:, 1] - centre[1], path[:, 0] - centre[0]))
    return float((angle[-1] - angle[0]) / (2 * math.pi))


def classify(path: np.ndarray, target: np.ndarray) -> dict:
    """Where a failing episode's second half goes: ``wall`` (over half its steps on the domain's edge, where
    the env clamps it), ``orbits the goal`` or ``hovers by the goal`` (median distance under ``NEAR_GOAL``, with
    or without a full turn around it), ``circles a gyre`` (a full turn around a gyre's centre), else ``drifts``."""
    half = path[path.shape[0] // 2 :]
    (x0, x1), (y0, y1) = DOMAIN
    edge = np.minimum.reduce([half[:, 0] - x0, x1 - half[:, 0], half[:, 1] - y0, y1 - half[:, 1]])
    distance = np.linalg.norm(half - target, axis=-1)
    centres = np.array(GYRE_CENTRES)
    centre = centres[np.argmin(np.linalg.norm(centres - half.mean(0), axis=-1))]
    facts = {
        "wall_fraction": float((edge < 1e-3).mean()),
        "median_distance": float(np.median(distance)),
        "min_distance": float(np.linalg.norm(path - target, axis=-1).min()),
        "turns_around_goal": winding(half, target),
        "turns_around_gyre": winding(half, centre),
    }
    if facts["wall_fraction"] > 0.5:
        kind = "wall"
    elif facts["median_distance"] < NEAR_GOAL:
        kind = "orbits the goal" if abs(facts["turns_around_goal"]) >= 1 else "hovers by the goal"
    elif abs(facts["turns_around_gyre"]) >= 1:
        kind = "circles a gyre"
    else:
        kind = "drifts"
    return {"class": kind, **facts}


def roll_out_everything(meta: dict) -> tuple[dict, object, torch.Tensor]:
    """``{(controller, seed): (returns, paths, lengths)}`` on the shared instances; the env and its params."""
    runs = [run for folder in GAPS.values() for run in find_policy_runs([folder])]
    env = make_env(runs[0].env_cfg, batch_size=meta["episodes"], seed=meta["seed"])
    instances = start_state(env, env.reset())
    results = {}

    def record(key, rollout):
        paths, lengths = positions_until_done(rollout)
        results[key] = (rollout_returns(rollout)["return"].numpy(), paths, lengths)

    for run in runs:
        if run.agent in LEARNED:
            from hyperrl.agents.policy import load_policy

            rollout, _ = policy_rollout(env, env.reset(instances.clone()), load_policy(run.path))
            record((run.agent, str(run.seed)), rollout)
            log.info("%s seed %s rolled out", run.agent, run.seed)
    settings = PlannerSettings(**meta["mpc"])
    record(("mpc", ""), mpc(env, env.reset(instances.clone()), settings=settings, seed=meta["seed"], progress=True))
    shape = (meta["episodes"], env.max_steps, env.action_dim)
    random_actions = 2 * torch.rand(shape, generator=torch.Generator().manual_seed(meta["seed"])) - 1
    record(("random", ""), replay(env, env.reset(instances.clone()), random_actions))
    record(("zero", ""), replay(env, env.reset(instances.clone()), torch.zeros(shape)))
    return results, env, instances["params"]


def failure_rows(results: dict, params: torch.Tensor, committed: list[dict], max_steps: int) -> list[dict]:
    """One row per rolled-out episode that never reaches the goal, with its class and the committed return."""
    committed_return = {(r["agent"], r["seed"], int(r["instance"])): float(r["return"]) for r in committed}
    rows = []
    for (agent, seed), (returns, paths, lengths) in results.items():
        for i in np.nonzero(lengths >= max_steps)[0]:
            target = params[i, :2].numpy()
            then = committed_return.get((agent, seed, int(i)), math.nan)
            rows.append(
                {"controller": agent, "seed": seed, "instance": int(i), "return": float(returns[i]),
                 "committed_return": then, **classify(paths[i], target)}
            )  # fmt: skip
    return rows


# ---------------------------------------------------------------------------- the figure
def worst_instances(committed: list[dict], max_steps: int, count: int) -> list[int]:
    """The instances on which the most learned episodes (every seed) never reach the goal."""
    failures = defaultdict(int)
    for r in committed:
        if r["agent"] in LEARNED and int(r["length"]) >= max_steps:
            failures[int(r["instance"])] += 1
    return sorted(failures, key=lambda i: -failures[i])[:count]


def draw_flow(ax, A: float, omega: float, eps: float) -> None:
    """Streamlines of the flow at t = 0 (the gyre moves with period 2 pi / omega)."""
    xs, ys = np.linspace(*DOMAIN[0], 60), np.linspace(*DOMAIN[1], 30)
    X, Y = np.meshgrid(xs, ys)
    u, v = double_gyre_velocity(torch.tensor(X), torch.tensor(Y), 0.0, A, eps, omega)
    ax.streamplot(X, Y, u.numpy(), v.numpy(), color="0.8", density=0.8, linewidth=0.6, arrowsize=0.6)


def plot_trajectories(results: dict, params: torch.Tensor, instances: list[int], eps: float, tol: float, path: Path):
    columns = [a for a in LEARNED if (a, "0") in results]
    fig, axes = plt.subplots(len(instances), len(columns), figsize=(3.2 * len(columns), 1.9 * len(instances)))
    axes = np.atleast_2d(axes)
    _, mpc_paths, mpc_lengths = results[("mpc", "")]
    for row, i in enumerate(instances):
        x_t, y_t, A, omega = params[i].tolist()
        for col, agent in enumerate(columns):
            ax = axes[row, col]
            draw_flow(ax, A, omega, eps)
            _, paths, lengths = results[(agent, "0")]
            ax.plot(*mpc_paths[i, : mpc_lengths[i] + 1].T, color="k", lw=1.2)
            ax.plot(*paths[i, : lengths[i] + 1].T, color="C3", lw=0.9, alpha=0.85)
            ax.add_patch(plt.Circle((x_t, y_t), math.sqrt(tol), color="C2", alpha=0.8, zorder=3))
            ax.plot(*paths[i, 0], "o", color="C0", ms=4, zorder=3)
            ax.set(xlim=DOMAIN[0], ylim=DOMAIN[1], aspect="equal", xticks=[], yticks=[])
            reached = f"{lengths[i]} steps" if lengths[i] < paths.shape[1] - 1 else "never reaches"
            ax.set_title(f"{agent}: {reached}; MPC: {mpc_lengths[i]} steps", fontsize=7)
            if col == 0:
                ax.set_ylabel(f"instance {i}\nA={A:.2f}, ω={omega:.2f}", fontsize=7)
    fig.suptitle("gyre_param, worst instances: each policy (seed 0, red) beside MPC (black); goal green, start blue")
    fig.tight_layout()
    save_figure(fig, path)


# ---------------------------------------------------------------------------- tables
def write_csv(path: Path, rows: list[dict]) -> None:
    with open(path, "w", newline="") as fh:
        writer = csv.DictWriter(fh, list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)


def reach_markdown(table: list[dict], classes: dict, machine: dict) -> str:
    lines = [
        "| controller | seeds | reaches the goal | median steps to reach | mean cost | cost of a reaching episode "
        "| reaching cost / MPC's there | cost of a failing episode | share of cost from failing episodes "
        "| failing episodes (classes) |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in table:
        spread = f" ± {100 * r['reach_rate_seed_std']:.0f}" if r["seeds"] > 1 else ""
        kinds = ", ".join(f"{k} {n}" for k, n in sorted(classes.get(r["controller"], {}).items(), key=lambda x: -x[1]))
        lines.append(
            f"| {r['controller']} | {r['seeds'] or '-'} | {100 * r['reach_rate']:.0f}%{spread} "
            f"| {r['median_steps_to_reach']:.1f} | {r['mean_cost']:.1f} | {r['mean_cost_reaching']:.1f} "
            f"| {r['reaching_cost_over_mpc']:.2f}x "
            f"| {r['mean_cost_failing']:.1f} | {100 * r['cost_share_failing']:.0f}% | {kinds or '-'} |"
        )
    lines.append(
        f"\nReach rate: of every seed's 32 episodes (± the spread over seeds). Classes: the rolled-out episodes that "
        f"never reach the goal (the committed actors; seeds without a committed actor are not rolled out). "
        f"Machine: {machine['cpu']} ({machine['cpu_capability']}), torch {machine['torch']}, one thread."
    )
    return "\n".join(lines) + "\n"


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=HERE / "diagnosis")
    parser.add_argument("--worst", type=int, default=4, help="instances in the trajectory figure")
    args = parser.parse_args()
    logging.basicConfig(level=logging.INFO, format="%(message)s")
    torch.set_num_threads(1)
    committed, meta = committed_episodes()
    max_steps = int(meta["max_steps"])
    args.out.mkdir(parents=True, exist_ok=True)
    table = reach_table(committed, max_steps)
    results, env, params = roll_out_everything(meta)
    failures = failure_rows(results, params, committed, max_steps)
    write_csv(args.out / "reach.csv", table)
    write_csv(args.out / "failures.csv", failures)
    classes: dict[str, dict[str, int]] = defaultdict(lambda: defaultdict(int))
    for row in failures:
        classes[row["controller"]][row["class"]] += 1
    (args.out / "reach.md").write_text(reach_markdown(table, classes, machine_record()))
    worst = worst_instances(committed, max_steps, args.worst)
    plot_trajectories(results, params, worst, float(meta["env_config"]["eps"]), env.goal_tolerance,
                      args.out / "trajectories.png")  # fmt: skip
    gaps = [abs(r["return"] - r["committed_return"]) for r in failures if not math.isnan(r["committed_return"])]
    log.info("largest difference from a committed return: %.3g", max(gaps, default=0.0))


if __name__ == "__main__":
    main()

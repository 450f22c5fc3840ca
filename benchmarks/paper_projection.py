"""Project the wall time of the full paper protocol from short slices of it (``benchmarks/gpu_check.sh``).

Each argument is a run folder of ``train.py protocol=paper`` cut short (``protocol.total_episodes``,
``protocol.warmup_episodes`` lowered). From its ``metrics.csv`` (cumulative ``seconds`` per episode) it
takes the seconds per warm-up episode (random actions, no updates) and per training episode
(collection + ``updates_per_episode`` updates + its share of evaluations), and projects one run of the
paper protocol (``conf/protocol/paper.yaml``: 100 warm-up and 1900 training episodes) and the whole
study of 4 tasks x 5 agents x 5 seeds. ``ks`` and ``gyre`` are projected with the timings of
``ks_param`` and ``gyre_param`` (same envs and networks); agents not measured take the timings of
``td3`` (the MLP baselines are td3's networks) unless they are hypernetwork agents (``hyperl``'s). Slices in
another precision than fp32 (the ``precision`` key) are projected on their own: one line per precision.

    python benchmarks/paper_projection.py RUN_DIR [RUN_DIR ...]
"""

from __future__ import annotations

import csv
import sys
from pathlib import Path

from omegaconf import OmegaConf

from hyperrl.common.cli import OneLineArgumentParser

PAPER = Path(__file__).resolve().parents[1] / "conf" / "protocol" / "paper.yaml"
PAPER_AGENTS = {"hyperl": "hyperl", "td3": "td3", "td3_huber": "td3", "td3_2layers": "td3", "td3_nomu": "td3"}
TASKS = {"ks": "ks_param", "ks_param": "ks_param", "gyre": "gyre_param", "gyre_param": "gyre_param"}
SEEDS = 5


def slice_timings(run_dir: Path) -> dict[str, float | str]:
    """Seconds per warm-up and per training episode, frames/s and updates/s of one slice."""
    config = OmegaConf.load(run_dir / "config.yaml")
    with open(run_dir / "metrics.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    warm = [r for r in rows if int(r["updates"]) == 0]
    train = [r for r in rows if int(r["updates"]) > 0]
    if not warm or not train:
        raise ValueError(f"{run_dir}: the slice needs warm-up and training episodes")
    warm_seconds = float(warm[-1]["seconds"])
    train_seconds = float(train[-1]["seconds"]) - warm_seconds
    frames = sum(int(r["length"]) for r in rows)
    return {
        "env": config.env.name,
        "agent": config.agent.name,
        "precision": config.get("precision", "fp32"),
        "warm_episode_s": warm_seconds / len(warm),
        "train_episode_s": train_seconds / len(train),
        "frames_per_s": frames / float(rows[-1]["seconds"]),
        "warm_frames_per_s": sum(int(r["length"]) for r in warm) / warm_seconds,
        "updates_per_s_with_collection": (int(train[-1]["updates"])) / train_seconds,
    }


def main(argv: list[str] | None = None) -> int:
    parser = OneLineArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("runs", nargs="+", type=Path)
    args = parser.parse_args(argv)
    missing = [str(r) for r in args.runs if not (r / "metrics.csv").is_file() or not (r / "config.yaml").is_file()]
    if missing:
        parser.error(f"not a run folder (metrics.csv, config.yaml): {missing}")
    paper = OmegaConf.load(PAPER).protocol
    train_episodes = paper.total_episodes - paper.warmup_episodes
    measured = {}
    print(
        "| env | agent | precision | warm-up s/episode | training s/episode | frames/s | updates/s (with collection) "
        "| projected paper run |"
    )
    print("| --- | --- | --- | ---: | ---: | ---: | ---: | ---: |")
    for run in args.runs:
        t = slice_timings(run)
        run_s = paper.warmup_episodes * t["warm_episode_s"] + train_episodes * t["train_episode_s"]
        measured[t["env"], t["agent"], t["precision"]] = run_s
        print(
            f"| {t['env']} | {t['agent']} | {t['precision']} | {t['warm_episode_s']:.2f} | {t['train_episode_s']:.2f} "
            f"| {t['frames_per_s']:,.0f} | {t['updates_per_s_with_collection']:,.0f} | {run_s / 3600:.2f} h |"
        )
        print(f"frames_per_s[{t['env']},{t['agent']}]: {t['frames_per_s']:.0f}")
        print(f"updates_per_s[{t['env']},{t['agent']}]: {t['updates_per_s_with_collection']:.1f}")
    for precision in sorted({key[2] for key in measured}):
        total, gaps = 0.0, []
        for task, measured_env in TASKS.items():
            for agent, like in PAPER_AGENTS.items():
                key = (measured_env, agent, precision)
                key = key if key in measured else (measured_env, like, precision)
                if key not in measured:
                    gaps.append(f"{task}/{agent}")
                    continue
                total += SEEDS * measured[key]
        print(
            f"\nfull paper protocol in {precision} ({len(TASKS)} tasks x {len(PAPER_AGENTS)} agents x {SEEDS} seeds, "
            "one at a time):"
        )
        suffix = "" if precision == "fp32" else f"_{precision}"
        if gaps:
            print(f"projected_paper_protocol_hours{suffix}: n/a (no slice for {', '.join(gaps)})")
        else:
            print(f"projected_paper_protocol_hours{suffix}: {total / 3600:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Is it the input or the net that keeps the regression from the teacher? ``python .../phase_probe.py RUN``.

A gyre DAgger run's aggregated data set (its ``checkpoint.pt``, as ``refit.py`` reads it) is fitted by the
baselines' MLP actor (``hyperrl.nets.MLPActor``) for each input and width: the run's input ``[observation,
params]``, and the same with the flow's phase ``[sin(omega t), cos(omega t)]`` appended (``t = k dt``, ``k`` from
the observation's ``k / max_steps``: what ``GyreEnv(observe_phase=True)`` observes), each with the run's 256-256
net and a 512-512-512 one. The same 10% of the states are held out, the same seed, Adam at 1e-3 and the run's
batch size for ``--updates`` steps; it prints the training and held-out squared error per action coordinate and
writes them to ``--out`` as CSV.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch
import yaml
from refit import aggregated_data, training_rows  # this folder's script: its data set and held-out rows
from tqdm import tqdm

from hyperrl.envs.factory import make_env
from hyperrl.nets import MLPActor
from hyperrl.training.imitation_loop import STORED_KEYS
from hyperrl.training.persistence import load_checkpoint

WIDTHS = ((256, 256), (512, 512, 512))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a finished gyre DAgger run folder with its checkpoint.pt")
    parser.add_argument("--updates", type=int, default=20_000)
    parser.add_argument("--out", type=Path, help="CSV of the four fits' losses")
    args = parser.parse_args()
    torch.set_num_threads(1)
    config = yaml.safe_load((Path(args.run) / "config.yaml").read_text())
    data = aggregated_data(load_checkpoint(Path(args.run) / "checkpoint.pt"), config["protocol"]["buffer_size"])
    env = make_env({**config["env"], "observe_phase": True}, batch_size=1, seed=0)
    observation, params, label = (data[key] for key in STORED_KEYS)
    inputs = {"observation, params": torch.cat([observation, params], -1)}
    inputs["observation, params, phase"] = torch.cat([inputs["observation, params"], flow_phase(env, data)], -1)
    train = training_rows(len(label))
    print(f"{len(label)} labelled states")
    results = []
    for hidden in WIDTHS:
        for name, x in inputs.items():
            torch.manual_seed(0)
            net = fit(x[train], label[train], hidden, args.updates, int(config["protocol"]["batch_size"]))
            with torch.no_grad():
                losses = [float(((net(x[part]) - label[part]) ** 2).mean()) for part in (train, ~train)]
            results.append({"input": name, "hidden": "-".join(map(str, hidden)), "updates": args.updates,
                         "training_loss": round(losses[0], 4), "held_out_loss": round(losses[1], 4)})  # fmt: skip
            print(f"{name:28s} {results[-1]['hidden']:12s} training {losses[0]:.4f}, held-out {losses[1]:.4f}")
    if args.out:
        with open(args.out, "x", newline="") as fh:  # never over a former probe
            writer = csv.DictWriter(fh, fieldnames=list(results[0]))
            writer.writeheader()
            writer.writerows(results)


def flow_phase(env, data) -> torch.Tensor:
    """``[sin(omega t), cos(omega t)]`` of each stored state, as ``env`` (with ``observe_phase``) observes it."""
    step = torch.round(data["observation"][:, 2] * env.max_steps)
    return env.observe(data["observation"][:, :2], step, data["params"])[:, 3:]


def fit(x: torch.Tensor, y: torch.Tensor, hidden: tuple[int, ...], updates: int, batch: int) -> MLPActor:
    net = MLPActor(x.shape[1], y.shape[1], hidden)
    optimizer = torch.optim.Adam(net.parameters(), 1e-3)
    for _ in tqdm(range(updates), desc=f"{'-'.join(map(str, hidden))}, input {x.shape[1]}", leave=False):
        rows = torch.randint(len(x), (batch,))
        loss = ((net(x[rows]) - y[rows]) ** 2).mean()
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()
    return net


if __name__ == "__main__":
    main()

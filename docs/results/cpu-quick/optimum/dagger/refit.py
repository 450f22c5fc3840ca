"""Does a longer regression fit the teacher better? ``python .../optimum/dagger/refit.py RUN --out DIR``.

A DAgger run's ``checkpoint.pt`` holds its aggregated data set (every labelled state of its 200 episodes). This
fits a fresh actor of the run's agent (or ``--agent``), from the run's seed, to that data set for each budget of
``--updates`` Adam steps (the run's batch size and rate; 10% of the states held out), and writes
``DIR/<agent>_updates<N>/actor.pt``, a folder that ``python -m hyperrl.control ... --include-unfinished``
evaluates on the MPC's instances. It prints the training and held-out loss per budget, beside the run's own last loss.

It is behaviour cloning on the states the run's DAgger iterations visited, not a DAgger run: it says whether the
regression or the data limits the imitation. ``checkpoint.pt`` is not committed (it holds the replay data); a
run re-made with ``python train.py +study=dagger ...`` has it.
"""

from __future__ import annotations

import argparse
import csv
from pathlib import Path

import torch
import yaml
from tqdm import tqdm

from hyperrl.agents.base import env_dims
from hyperrl.agents.dagger import build_dagger_agent
from hyperrl.agents.policy import policy_record, save_policy
from hyperrl.common.run_folder import POLICY_FILE
from hyperrl.envs.factory import make_env
from hyperrl.training.collection import make_replay_buffer
from hyperrl.training.imitation_loop import STORED_KEYS
from hyperrl.training.persistence import load_checkpoint


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run", help="a finished DAgger run folder with its checkpoint.pt")
    parser.add_argument("--out", required=True)
    parser.add_argument("--updates", type=int, nargs="+", default=[10_000, 50_000, 200_000])
    parser.add_argument("--agent", help="fit this DAgger agent instead of the run's (dagger, hyperl_dagger)")
    args = parser.parse_args()
    torch.set_num_threads(1)
    run, out = Path(args.run), Path(args.out)
    config = yaml.safe_load((run / "config.yaml").read_text())
    checkpoint = load_checkpoint(run / "checkpoint.pt")
    protocol = config["protocol"]
    data = aggregated_data(checkpoint, protocol["buffer_size"])
    train = training_rows(len(data))
    env = make_env(config["env"], batch_size=1, seed=0)
    out.mkdir(parents=True, exist_ok=True)
    with open(run / "metrics.csv", newline="") as fh:
        last_loss = [r["actor_loss"] for r in csv.DictReader(fh)][-1]
    print(f"{run}: {len(data)} labelled states; the run's last regression loss {float(last_loss):.4f}")
    name = args.agent or config["agent"]["name"]
    batch, train_rows = int(protocol["batch_size"]), data[train]
    for updates in args.updates:
        torch.manual_seed(int(config["seed"]))
        agent = build_dagger_agent(name, env, config["agent"] if name == config["agent"]["name"] else None)
        (optimizer,) = agent.optimizers()
        for _ in tqdm(range(updates), desc=f"{updates} updates", leave=False):
            agent.update(optimizer, train_rows[torch.randint(len(train_rows), (batch,))])
        with torch.no_grad():
            losses = [float(agent.loss(data[rows])["loss_actor"]) for rows in (train, ~train)]
        record = policy_record(agent.name, agent.config, agent.actor, env_dims(env), config["env"],
                               seed=int(config["seed"]), refit_updates=updates)  # fmt: skip
        (out / f"{name}_updates{updates}").mkdir(exist_ok=True)
        save_policy(record, out / f"{name}_updates{updates}" / POLICY_FILE)
        print(f"{name}, {updates} updates: training loss {losses[0]:.4f}, held-out loss {losses[1]:.4f}")


def training_rows(n: int) -> torch.Tensor:
    """Which of ``n`` labelled states are fitted: all but the same 10%, whatever the script that fits them."""
    train = torch.ones(n, dtype=torch.bool)
    train[torch.randperm(n, generator=torch.Generator().manual_seed(0))[: n // 10]] = False
    return train


def aggregated_data(checkpoint: dict, size: int):
    """The run's aggregated data set: its replay buffer's stored states, as one TensorDict."""
    buffer = make_replay_buffer(size, 1, torch.device("cpu"))
    buffer.load_state_dict(checkpoint["buffer"]["replay"])
    return buffer[: len(buffer)].select(*STORED_KEYS)


if __name__ == "__main__":
    main()

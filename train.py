"""Train an agent on a parametric system: ``python train.py [env=...] [agent=...] [protocol=...] [seed=...]``.

A thin Hydra entry point; the algorithm lives in :func:`hyperrl.trainer.train`. Examples::

    python train.py                                             # gyre_param, hyperl, quick protocol
    python train.py env=ks_param agent=td3 protocol=paper device=cuda
    python train.py env=gyre_param agent=hyperl seed=0,1,2 -m   # a sweep (add hydra/launcher=joblib)
    python train.py resume=true hydra.run.dir=runs/...          # continue an interrupted run
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hyperrl.trainer import ConfigError, train

CONF = Path(__file__).resolve().parent / "conf"
GROUPS = ("env", "agent", "protocol")


def check_group_choices(argv: list[str]) -> None:
    """Fail in one line on ``env=nope`` instead of Hydra's multi-line report."""
    for arg in argv:
        key, sep, value = arg.partition("=")
        key = key.lstrip("+~")
        if not sep or key not in GROUPS:
            continue
        known = sorted(p.stem for p in (CONF / key).glob("*.yaml"))
        for choice in value.split(","):
            if choice not in known:
                raise ConfigError(f"unknown {key} {choice!r}; choose one of {known}")


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig) -> None:
    torch.set_flush_denormal(True)  # denormals slow small-MLP updates on CPU several-fold
    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg.torch_threads))
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        summary = train(cfg, run_dir)
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    if summary.get("skipped"):
        logging.getLogger("train").info("finished before, skipped: %s", run_dir)
        return
    logging.getLogger("train").info(
        "done: %s episodes, first eval %.2f, final eval %.2f, random policy %.2f -> %s",
        summary["episodes"],
        summary["first_eval_return"] or float("nan"),
        summary["final_eval_return"] or float("nan"),
        summary["random_return"],
        run_dir,
    )


if __name__ == "__main__":
    try:
        check_group_choices(sys.argv[1:])
    except ConfigError as err:
        print(f"error: {err}", file=sys.stderr)
        sys.exit(2)
    main()

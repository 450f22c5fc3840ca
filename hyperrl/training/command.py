"""``hyperrl-train``, ``python -m hyperrl.train`` and ``python train.py``: one Hydra command, from any folder.

Each takes the same Hydra arguments (``key=value`` overrides, ``-m`` sweeps, ``--config-dir`` for a user's own
configs); :func:`main` runs the :mod:`~hyperrl.training.preflight` on them, then Hydra. Examples::

    hyperrl-train                                             # gyre_param, hyperl, quick protocol
    hyperrl-train env=ks_param agent=td3 protocol=paper device=cuda
    hyperrl-train env=gyre_param agent=hyperl seed=0,1,2 -m   # a sweep (add hydra/launcher=joblib)
    hyperrl-train resume=true hydra.run.dir=runs/...          # continue an interrupted run
    hyperrl-train --config-dir my_conf env=my_env             # your own system (docs/own-system.md)
"""

from __future__ import annotations

import logging
import sys
from pathlib import Path

import hydra
import torch
from hydra.core.hydra_config import HydraConfig
from omegaconf import DictConfig

from hyperrl.common.errors import ConfigError, fail, os_error
from hyperrl.common.run_folder import CHECKPOINT_FILE
from hyperrl.training.preflight import CONF, check_threads, preflight
from hyperrl.training.train import train

__all__ = ["main", "options_first", "train_job"]


@hydra.main(version_base="1.3", config_path=str(CONF), config_name="config")
def train_job(cfg: DictConfig) -> None:
    """One Hydra job: train ``cfg`` into Hydra's output folder; bad input and failed writes are one ``error:`` line."""
    torch.set_flush_denormal(True)  # denormals slow small-MLP updates on CPU several-fold
    run_dir = Path(HydraConfig.get().runtime.output_dir)
    try:
        check_threads(cfg)
        if cfg.get("torch_threads"):
            torch.set_num_threads(int(cfg.torch_threads))
        summary = train(cfg, run_dir)
    except ConfigError as err:
        fail(str(err))
    except OSError as err:  # no space, a file-size limit, no permission: the files written before stay intact
        resumable = (run_dir / CHECKPOINT_FILE).exists()
        hint = "; once it can be written, resume=true continues from the last checkpoint" if resumable else ""
        fail(f"cannot write {err.filename or run_dir}: {os_error(err)}{hint}")
    if summary.get("skipped"):
        logging.getLogger("train").info("finished before, skipped: %s", run_dir)
        return
    logging.getLogger("train").info(
        "done: %s episodes, %s updates, first eval %.2f, final eval %.2f, random policy %.2f -> %s",
        summary["episodes"],
        summary["updates"],
        summary["first_eval_return"] or float("nan"),
        summary["final_eval_return"] or float("nan"),
        summary["random_return"],
        run_dir,
    )


# Hydra's flags that take no value; the others (--config-dir DIR, --cfg job, ...) take the next word.
FLAGS = {"-m", "--multirun", "-r", "--run", "--resolve", "-h", "--help", "--hydra-help", "--version"}
OPTIONAL_VALUE = {"--info": {"all", "config", "defaults", "defaults-tree", "plugins", "searchpath"}}


def options_first(argv: list[str]) -> list[str]:
    """``argv`` with Hydra's options before the overrides, so that ``env=x -m seed=0,1`` is a sweep.

    Hydra reads its command line with ``argparse``, which takes the overrides at their first place only and refuses
    ``key=value`` words after an option; the order of the options and of the overrides is kept.

    Example:
        >>> options_first(["env=x", "-m", "seed=0,1", "--config-dir", "my_conf"])
        ['-m', '--config-dir', 'my_conf', 'env=x', 'seed=0,1']
    """
    options, overrides, words = [], [], iter(argv)
    for word in words:
        if not word.startswith("-") or word == "-":
            overrides.append(word)
            continue
        options.append(word)
        name = word.partition("=")[0]
        if "=" in word or name in FLAGS:
            continue
        if name in OPTIONAL_VALUE:
            following = next(words, None)
            if following is not None:
                (options if following in OPTIONAL_VALUE[name] else overrides).append(following)
            continue
        following = next(words, None)
        if following is not None:
            options.append(following)
    return options + overrides


def main() -> None:
    """Check every run of the command line (one ``error:`` line and exit code 2 on bad input), then run Hydra."""
    sys.argv[1:] = options_first(sys.argv[1:])
    try:
        preflight(sys.argv[1:])
    except ConfigError as err:
        fail(str(err))
    train_job()

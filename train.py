"""Train an agent on a parametric system: ``python train.py [env=...] [agent=...] [protocol=...] [seed=...]``.

The same command as ``hyperrl-train`` and ``python -m hyperrl.train`` (:mod:`hyperrl.training.command`): Hydra
overrides, ``-m`` sweeps and ``--config-dir`` for your own configs. Bad input is one line ``error: …`` and exit
code 2, before anything is written.
"""

from hyperrl.training.command import main

if __name__ == "__main__":
    main()

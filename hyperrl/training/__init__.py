"""Training runs: :func:`hyperrl.training.train.train` and the Hydra entry point behind ``hyperrl-train``.

- :mod:`~hyperrl.training.train`: every check, the resume decision, then the agent family's loop;
- :mod:`~hyperrl.training.replay_loop`: the paper's Algorithm 2 (TD3, SAC) on TorchRL's collector and buffer;
- :mod:`~hyperrl.training.physics_loop`: SHAC's windows through the differentiable physics;
- :mod:`~hyperrl.training.imitation_loop`: DAgger's imitation of the system's MPC;
- :mod:`~hyperrl.training.run`: what both loops share (the run folder's files, loggers, checkpoint, evaluations);
- :mod:`~hyperrl.training.protocol`, :mod:`~hyperrl.training.config_schema`: the run's contract and its schemas;
- :mod:`~hyperrl.training.persistence`, :mod:`~hyperrl.training.lock`: checkpoints, metrics, one writer per folder;
- :mod:`~hyperrl.training.collection`, :mod:`~hyperrl.training.loggers`: the collector and buffer, W&B and tqdm;
- :mod:`~hyperrl.training.command`: ``hyperrl-train``, ``python -m hyperrl.train`` and ``python train.py``.
"""

# python train.py [env=...] [agent=...] [protocol=...] [seed=...] [device=...]
defaults:
  - train_schema      # the typed contract (hyperrl/training/config_schema.py): Hydra rejects wrong types and unknown keys
  - env: gyre_param
  - agent: hyperl
  - protocol: quick
  - _self_

seed: 0
device: auto          # auto | cpu | cuda | cuda:1 ...
params_source: "true"  # what the policy sees of mu: true | nominal | noisy:SIGMA | learned:PATH (docs/estimation.md)
init_actor: null      # PATH (an actor.pt or its run folder): start from that policy's actor, e.g. SHAC from a DAgger run
precision: fp32       # fp32 | bf16 (autocast in the networks) | bf16-matmul: docs/precision.md
torch_threads: 1      # intra-op threads on CPU; measured: 2 threads are 5-10x slower once another process shares 2 cores
resume: auto          # auto: continue an interrupted run of this config in hydra.run.dir, leave a finished one;
                      # true: continue it or fail; false: fail on any run there. Another config's run: always refused
overwrite: false      # true: remove the run in hydra.run.dir first (of any config) and start over

collector:
  # false: an iteration continues from the collector's own reset of the envs that ended at the last
  # frame (one KS burn-in per episode instead of two); the trainer still resets an iteration that would
  # start with an env mid-episode. true: every env reset at each iteration (the study's runs).
  reset_at_each_iter: false

logger:
  progress: true      # tqdm bar
  wandb:
    mode: offline     # offline | online | disabled
    project: hyperrl

hydra:
  job:
    name: train       # the job's log is train.log, whichever entry point (hyperrl-train, python train.py) ran it
    chdir: false
    config:
      override_dirname:  # a sweep's other keys name a folder level, so that no two of its jobs share a folder
        exclude_keys: [env, agent, protocol, seed, resume, overwrite, torch_threads, device, logger.progress,
                       logger.wandb.mode, logger.wandb.project]
  run:
    dir: runs/${env.name}/${agent.name}/${protocol.name}/seed${seed}_${now:%Y%m%d-%H%M%S}
  sweep:
    dir: multirun/${now:%Y%m%d-%H%M%S}
    subdir: ${env.name}/${agent.name}/${protocol.name}/${hydra.job.override_dirname}/seed${seed}

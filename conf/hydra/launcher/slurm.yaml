# SLURM through submitit: python train.py ... hydra/launcher=slurm hydra.launcher.partition=gpu -m
defaults:
  - submitit_slurm

timeout_min: 720
nodes: 1
tasks_per_node: 1
cpus_per_task: 4
gpus_per_node: 1
mem_gb: 32
partition: null
array_parallelism: 32
submitit_folder: ${hydra.sweep.dir}/.submitit/%j

# @package hydra.launcher
# SLURM launcher for sweeps (pip install -e '.[slurm]'):
#   epn-train --multirun experiment=ablation hydra/launcher=slurm \
#     hydra.launcher.partition=gpu trainer=gpu
# Each job is one SLURM job; use trainer=ddp with tasks_per_node=devices for multi-GPU jobs.
defaults:
  - submitit_slurm
timeout_min: 720
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null

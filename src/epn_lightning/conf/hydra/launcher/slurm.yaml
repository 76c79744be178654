# @package hydra.launcher
# SLURM launcher for sweeps (pip install -e '.[slurm]'; docs/clusters.md):
#   epn-train --multirun experiment=ablation hydra/launcher=slurm ckpt_path=auto \
#     hydra.launcher.partition=gpu trainer=gpu
# Each job is one SLURM job; use trainer=ddp with tasks_per_node=devices for multi-GPU jobs.
#
# Requeue: submitit's, not Lightning's. SLURM sends USR2 signal_delay_s before the time limit (and
# on pre-emption); submitit then requeues the job with the same overrides, at most max_num_timeout
# times after a timeout (pre-emptions do not count). Pass ckpt_path=auto on the sweep's command line:
# a requeued job then resumes from its own checkpoints/last.ckpt, a job that never wrote one starts
# fresh. Lightning's SLURM auto-requeue acts on SIGUSR1 only, which these jobs are never sent: keep
# `signal` out of additional_parameters, or both would requeue the job.
defaults:
  - submitit_slurm
timeout_min: 720
signal_delay_s: 120
max_num_timeout: 3
cpus_per_task: 8
gpus_per_node: 1
tasks_per_node: 1
mem_gb: 32
nodes: 1
partition: null

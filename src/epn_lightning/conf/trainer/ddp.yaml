# Lightning DDP over several devices and nodes: trainer.devices=4 trainer.num_nodes=2.
# Plain `ddp` re-launches the script per rank: use it for single runs and SLURM jobs, NOT under
# a local --multirun (it would relaunch the whole sweep per rank; use trainer=ddp_sim there).
defaults:
  - cpu
accelerator: auto
devices: auto
num_nodes: 1
strategy: ddp
precision: 32-true          # float32 on GPU nodes (bf16-mixed was measured on CPU only: docs/results.md, "Speed and memory")
sync_batchnorm: false

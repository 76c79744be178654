# DDP simulated on CPU: 2 processes started with ddp_spawn (safe inside Hydra multiruns).
defaults:
  - cpu
accelerator: cpu
devices: 2
strategy: ddp_spawn

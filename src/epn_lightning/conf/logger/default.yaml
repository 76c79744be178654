# CSV always; wandb offline by default (`wandb sync <run dir>/wandb/offline-run-*` uploads later).
defaults:
  - csv
  - wandb

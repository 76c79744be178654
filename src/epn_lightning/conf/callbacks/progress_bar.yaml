# The console progress bar of every run: epn-train (through callbacks/default) and epn-eval.
# TQDM in both, so they look the same (Lightning's default is Rich where rich is installed).
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 20

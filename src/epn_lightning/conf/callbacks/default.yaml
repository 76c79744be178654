defaults:
  - progress_bar          # TQDM, shared with epn-eval (callbacks/progress_bar.yaml)
  - _self_

# Checkpoints: the best by validation ADE at 5 s, and last.ckpt (resume with ckpt_path=last).
# Two callbacks, because Lightning's save_last only rewrites last.ckpt when a new best is saved:
# last.ckpt would hold the best epoch, and a resumed run would repeat every epoch after it.
model_checkpoint:
  _target_: epn_lightning.callbacks.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best-epoch{epoch:02d}
  auto_insert_metric_name: false
  monitor: val/ade_5s
  mode: min
  save_top_k: 1
  save_last: false
last_checkpoint:
  _target_: epn_lightning.callbacks.RunCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: last              # checkpoints/last.ckpt, rewritten after every epoch
  monitor: null
  save_top_k: 1
  enable_version_counter: false
batch_seed:
  _target_: epn_lightning.callbacks.BatchSeed
  seed: ${seed}

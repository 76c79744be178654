# Checkpoints: last.ckpt (resume with ckpt_path=last) and the best by validation ADE at 5 s.
model_checkpoint:
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${paths.output_dir}/checkpoints
  filename: best-epoch{epoch:02d}
  auto_insert_metric_name: false
  monitor: val/ade_5s
  mode: min
  save_top_k: 1
  save_last: true
progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 20
batch_seed:
  _target_: epn_lightning.callbacks.BatchSeed
  seed: ${seed}

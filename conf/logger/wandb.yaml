# One wandb run per job: named by variant, grouped by sweep (or by dataset for single runs),
# tagged with dataset and variant. offline=false uploads live (needs network and `wandb login`).
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: epn-lightning
  save_dir: ${paths.output_dir}
  offline: true
  name: ${model.variant}
  group: null          # null: the sweep directory's name in a multirun, else "<dataset>-single"
  job_type: ${task_name}
  tags: null           # null: [dataset, variant] + top-level `tags`
  log_model: false

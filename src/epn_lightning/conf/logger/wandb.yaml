# One wandb run per job: named by variant, grouped by sweep (or by dataset for single runs),
# tagged with dataset and variant. offline=false uploads live (needs network and `wandb login`).
# docs/wandb.md: viewing and syncing offline runs, resuming, checkpoints as artifacts, wandb sweeps.
wandb:
  _target_: epn_lightning.loggers.WandbLogger
  project: epn-lightning
  save_dir: ${paths.output_dir}
  offline: true
  name: ${model.variant}
  group: null          # null: the sweep directory's name in a multirun, else "<dataset>-single"
  job_type: ${task_name}
  tags: null           # null: [dataset, variant] + top-level `tags`
  id: null             # null: a new id for a fresh run (a wandb agent's WANDB_RUN_ID under `wandb agent`);
                       # a resumed run (ckpt_path=...) continues the one in <run dir>/wandb_run_id
  log_model: false     # true: when a fit ends, the best checkpoint (artifact alias `best`) and last.ckpt
                       # (alias `last`) as versions of the artifact model-<run id>; all: after every save.
                       # Offline, wandb records them in the run and `wandb sync` uploads them
  settings:            # wandb.Settings
    max_end_of_run_summary_metrics: 0  # no summary table at the end (hundreds of test/ keys: metrics.json)

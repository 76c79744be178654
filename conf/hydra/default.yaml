# Run directories: outputs/<task>/<data>/<model>/<date_time> ; sweeps: outputs/<task>/multirun/<date_time>/<job>
run:
  dir: ${paths.log_dir}/${task_name}/${data.name}/${model.variant}/${now:%Y-%m-%d_%H-%M-%S}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${data.name}/${now:%Y-%m-%d_%H-%M-%S}
  subdir: ${hydra.job.num}_${model.variant}
job:
  chdir: false
callbacks:
  sweep_report:
    _target_: epn_lightning.report.hydra_callback.SweepReportCallback

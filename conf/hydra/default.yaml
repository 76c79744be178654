# Run directories: outputs/<task>/<data>/<model>/<date_time>_<pid> ; sweeps: outputs/<task>/multirun/<data>/<date_time>_<pid>/<job>
# (<pid>: the launching process's id, so runs started in the same second get their own directory)
run:
  dir: ${paths.log_dir}/${task_name}/${data.name}/${model.variant}/${now:%Y-%m-%d_%H-%M-%S}_${epn_run_id:}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${data.name}/${now:%Y-%m-%d_%H-%M-%S}_${epn_run_id:}
  subdir: ${hydra.job.num}_${model.variant}
job:
  chdir: false
callbacks:
  sweep_report:
    _target_: epn_lightning.report.hydra_callback.SweepReportCallback

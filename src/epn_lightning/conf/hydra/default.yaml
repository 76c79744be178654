# Run directories: outputs/<task>/<data>/<model>/<id> ; sweeps: outputs/<task>/multirun/<data>/<id>/<job>
# <id> (resolver epn_run_id, src/epn_lightning/run_claim.py): <date_time>_<pid>, so runs started in the
# same second get their own directory; under SLURM slurm-<job id>[.<srun step>], the same for every rank
# of an srun step and for a requeued job (docs/clusters.md)
run:
  dir: ${paths.log_dir}/${task_name}/${data.name}/${model.variant}/${epn_run_id:${now:%Y-%m-%d_%H-%M-%S}}
sweep:
  dir: ${paths.log_dir}/${task_name}/multirun/${data.name}/${epn_run_id:${now:%Y-%m-%d_%H-%M-%S}}
  subdir: ${hydra.job.num}_${model.variant}
job:
  chdir: false
callbacks:
  sweep_report:
    _target_: epn_lightning.report.hydra_callback.SweepReportCallback

# Primary config of `epn-export ckpt_path=CKPT out=FILE.pt2` (python -m epn_lightning.export_cli).
# Writes a torch.export program of the tensor-level prediction, traced on a synthetic 8-target
# scene; its targets, neighbours, plans and latent samples are dynamic sizes (export.py).
defaults:
  - _self_
  - override hydra/job_logging: none   # writes one file and prints its path: no log file, no run directory

task_name: export
ckpt_path: ???             # required: a .ckpt written by epn-train (a learned variant)
out: ???                   # required: the program's path, e.g. epn.pt2 (its directory is created)
plans: 16                  # candidate plans of the example the program is traced on (>= 1)

hydra:
  run:
    dir: .                 # nothing is written but `out`
  output_subdir: null

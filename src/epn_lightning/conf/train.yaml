# Primary config of `epn-train` (python -m epn_lightning.train). Compose with groups:
#   epn-train data=ngsim model=epn_r trainer=gpu data.root=/data/ngsim
defaults:
  - _self_                # first, so experiment/debug files can override top-level keys
  - data: highd            # highd | ngsim (root: null = the bundled SIMULATED sample)
  - model: epn             # see conf/model/: the Table 4 variants and the baselines
  - trainer: cpu           # cpu | gpu | ddp | ddp_sim
  - logger: default        # CSV + wandb (offline); logger=csv for CSV only
  - callbacks: default     # checkpoints (last + best val ADE@5s), progress bar, LR monitor
  - paths: default
  - hydra: default
  - experiment: null       # e.g. experiment=ablation (sweep over the Table 4 variants)
  - hparams_search: null   # e.g. hparams_search=optuna (a search that minimises optimized_metric)
  - debug: null            # debug=fast: a few batches per stage

task_name: train
seed: 42                   # seeds python, numpy, torch (and the dataloader workers)
ckpt_path: null            # resume: a checkpoint path, "last" for this run dir's last.ckpt, or "auto":
                           # last.ckpt if the run dir has one, else a fresh start (requeued / rerun cluster
                           # jobs and sweeps: docs/clusters.md); null = a fresh run
resume:                    # checks of ckpt_path against this run: the same variant and data, or refused
  allow_other_data: false  # true: resume on another dataset, root, split or preprocessing, with a warning
                           # and metrics.json's resumed_from (other sample settings stay refused)
overwrite_run_dir: false   # true: a fresh run (no ckpt_path) may replace another run's files in hydra.run.dir
                           # (or hydra.sweep.dir); false refuses such a directory (run_claim.py)
optimized_metric: null     # a validation metric (e.g. val/ade_5s) the run returns to a sweeper: the best
                           # epoch's value when it is the checkpoint's monitor, else the last epoch's;
                           # null = return nothing. Never a test metric (hparams_search=optuna sets it)
test_after_fit: true       # run the test split after training and write metrics.json
plan: recorded             # ego plan of the test pass: recorded | constant_velocity | brake | accelerate | left | right (src/epn_lightning/plans.py)
tags: []                   # extra wandb tags (dataset and variant are always added)

hydra:
  callbacks:
    search_objective:      # a multirun whose optimized_metric is not a validation metric is refused
      _target_: epn_lightning.search.SearchObjectiveCallback
      prog: epn-train
    run_claim:             # lock hydra.run.dir / hydra.sweep.dir; refuse one that holds another run's files
      _target_: epn_lightning.run_claim.RunClaimCallback
      prog: epn-train

# Primary config of `epn-eval ckpt_path=PATH` (python -m epn_lightning.evaluate).
# Evaluates a checkpoint on the test split of `data` and writes metrics.json, rmse.md/csv,
# ade_fde.md/csv, predictions.png and rmse_over_horizon.png into the run directory.
defaults:
  - _self_                # first, so experiment/debug files can override top-level keys
  - data: highd            # the checkpoint's data shape (T_h, T_f, rate, grid); highd_sim_eval = larger simulated test set
  - trainer: cpu
  - logger: csv            # logger=default adds a wandb run (offline)
  - callbacks: progress_bar  # the TQDM bar of epn-train (callbacks/progress_bar.yaml)
  - paths: default
  - hydra: default
  - debug: null            # debug=fast: a few test batches, a small data subset, under outputs/debug/

task_name: eval
seed: 42
ckpt_path: ???             # required: path to a .ckpt written by epn-train
plan: recorded             # ego plan shown to the model: recorded | constant_velocity | brake | accelerate | left | right (plans.py);
                           # another than recorded also writes plan_shift into metrics.json
model:
  variant: ${epn_ckpt_variant:}   # the run dir's name: the checkpoint's variant (from_checkpoint when it
                                  # cannot be read); informative only, the checkpoint decides the model
  compile: null                   # true / false: model.compile for this evaluation (the decoders' recurrence
                                  # compiled at inference); null = as trained
expect_variant: null       # set to a variant name to fail unless the checkpoint is that variant
sampling:                  # CVAE (EPN) variants only; null = as trained
  k: null                  # endpoint samples per target (trained: 6)
  sigma_t: null            # std of the latent prior N(0, sigma_T^2 I) (trained: 1.3)
  correction: null         # false: skip the endpoint correction (EPN with G_hat = G_bar)
overwrite_run_dir: false   # true: may replace another run's files in hydra.run.dir; false refuses such a directory

hydra:
  callbacks:
    run_claim:             # lock hydra.run.dir; refuse one that another process holds or that holds another run's files
      _target_: epn_lightning.run_claim.RunClaimCallback
      prog: epn-eval
      resumable: false     # ckpt_path is the checkpoint this command reads, not a run it continues

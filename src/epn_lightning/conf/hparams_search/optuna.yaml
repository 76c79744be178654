# @package _global_
# Optuna search over the learning rate, the KL weight and sigma_T, minimising a validation metric
# (never a test metric: the task function returns `optimized_metric`):
#   epn-train -m hparams_search=optuna [data=highd] [hydra.sweeper.n_trials=20]
# The best trial is written to <sweep dir>/optimization_results.yaml (best_params, best_value).
defaults:
  - override /hydra/sweeper: optuna

optimized_metric: val/ade_5s   # the validation metric each trial returns (checkpoints/best-* holds its best epoch)

hydra:
  mode: MULTIRUN
  sweeper:
    storage: null              # e.g. sqlite:///optuna.db to share or continue a study
    study_name: ${data.name}-${model.variant}
    n_jobs: 1
    direction: minimize        # every validation metric here is an error (ADE, FDE, RMSE, miss rate, loss)
    n_trials: 20
    sampler:
      _target_: optuna.samplers.TPESampler
      seed: ${seed}
      n_startup_trials: 10     # random trials before the TPE model proposes
    params:
      model.lr: tag(log, interval(1e-4, 1e-2))
      model.kl_weight: tag(log, interval(1e-3, 1e-1))
      model.sigma_t: interval(0.5, 2.0)

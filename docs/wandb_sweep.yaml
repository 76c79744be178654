# A wandb sweep of EPN on highD (docs/wandb.md): Bayesian search over the learning rate, the KL
# weight and sigma_T, selecting by the validation ADE at 5 s (never a test metric).
#   wandb sweep --project epn-lightning docs/wandb_sweep.yaml
#   wandb agent <entity>/epn-lightning/<sweep id>
program: epn-train
method: bayes
metric:
  name: val/ade_5s
  goal: minimize
parameters:
  model.lr:
    distribution: log_uniform_values
    min: 1.0e-4
    max: 1.0e-2
  model.kl_weight:
    distribution: log_uniform_values
    min: 1.0e-3
    max: 1.0e-1
  model.sigma_t:
    distribution: uniform
    min: 0.5
    max: 2.0
  trainer.max_epochs:
    value: 15
  logger.wandb.offline:
    value: false
command:
  - ${env}
  - ${program}
  - ${args_no_hyphens}

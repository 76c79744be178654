# @package _global_
# A smoke run: a few batches per stage, one epoch, small data subset. `debug=fast`
# (epn-train and epn-eval). Its runs and sweeps go under outputs/debug/, apart from real runs
# (a paths.log_dir given on the command line still wins).
paths:
  log_dir: ${paths.root_dir}/outputs/debug
trainer:
  max_epochs: 1
  limit_train_batches: 5
  limit_val_batches: 2
  limit_test_batches: 2
  num_sanity_val_steps: 0
  log_every_n_steps: 1
data:
  limit_samples: 2000

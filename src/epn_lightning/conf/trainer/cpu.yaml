# One CPU process. Paper §V-B: 15 epochs.
defaults: [_schema, _self_]   # the typed schema (src/epn_lightning/schemas.py): every Trainer argument, checked
_target_: lightning.pytorch.trainer.Trainer
accelerator: cpu
devices: 1
precision: ${epn_cpu_precision:}   # bf16-mixed on CPUs with AMX-BF16, else 32-true; trainer.precision=32-true forces float32
max_epochs: 15
gradient_clip_val: null      # e.g. 5.0 to clip gradient norms
deterministic: false
log_every_n_steps: 50
check_val_every_n_epoch: 1
num_sanity_val_steps: 1
limit_train_batches: null
limit_val_batches: null
limit_test_batches: null
default_root_dir: ${paths.output_dir}
checkpoint_every_n_steps: null   # N: also rewrite checkpoints/last.ckpt every N training steps (exact mid-epoch resume)

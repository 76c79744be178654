# Primary config of `epn-predict ckpt_path=PATH` (python -m epn_lightning.predict_cli).
# Predicts every target of one scene under several ego plans and writes predictions.csv,
# plans.csv, summary.json and scene.png into the run directory.
defaults:
  - _self_
  - data: highd            # where the scene comes from (the checkpoint's data shape: T_h, T_f, rate, grid)
  - paths: default
  - hydra: default

task_name: predict
ckpt_path: ???             # required: path to a .ckpt written by epn-train
device: null               # cpu (default) | cuda
precision: 32-true         # 32-true (float32) | bf16-mixed (bfloat16 matrix products: faster on CPUs with AMX; docs/results.md, "Speed and memory")
seed: 42                   # latent draws of the CVAE variants (shared by all plans)
k: null                    # CVAE variants: latent samples per target, 1..1000 (null: as trained); plans x targets x k is bounded by the memory it needs
scene:
  recording: null          # recording name (e.g. 01_upper); null with frame/ego null: auto-pick
  frame: null              # raw frame number of t; null (with ego null): the scene with the most targets
  ego: null                # ego vehicle id
  split: test              # the auto-pick looks for a scene whose targets are all in this split
plans: [recorded, brake, left]   # plan rules (plans.py): recorded constant_velocity brake accelerate left right
plans_csv: null            # optional CSV of own plans (plan, step, x_m, y_m; steps 1..T_f, scene frame), added after `plans`
lane_width_m: 3.6576       # lane width of the left / right plans (12 ft)
model:
  variant: ${epn_ckpt_variant:}   # the run dir's name: the checkpoint's variant (from_checkpoint when it
                                  # cannot be read); informative only, the checkpoint decides the model
overwrite_run_dir: false   # true: may replace another run's files in hydra.run.dir; false refuses such a directory

hydra:
  callbacks:
    run_claim:             # lock hydra.run.dir; refuse one that another process holds or that holds another run's files
      _target_: epn_lightning.run_claim.RunClaimCallback
      prog: epn-predict
      resumable: false     # ckpt_path is the checkpoint this command reads, not a run it continues

# @package _global_
# EPN with the settings under which its ego plan makes it most accurate (docs/results.md, "What the
# plan could add"): a conditional CVAE and the plan as the ego's deviation from its own constant
# velocity, the plan LSTM's state also fused directly. On the simulated highd_interaction preset
# (short runs) followers' RMSE at 5 s is 14 % below the same model without the plan (6 seeds) and
# 15 % below the default (3 seeds); a braking plan moves followers back by only 3 m (experiment=plan_informed,
# with the car-following prior, by 24 m). Laterally 0.15 m worse than the default on highD-format data.
#   epn-train experiment=plan_deviation data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: plan_deviation
model:
  kl_weight: 0.1                # default 0.01 (the paper's weight 1 in metres): the posterior then carries the future alone
  net:
    plan_frame: ego_deviation   # default target (paper)
    plan_fusion: grid_direct    # default grid (paper)

# @package _global_
# EPN with the plan read as the ego's deviation from its own constant velocity through the plan LSTM
# (docs/results.md, "What the plan could add"): a conditional CVAE, plan_frame=ego_deviation, the plan
# LSTM's state also fused directly, and no plan gain. Before the gain became the default it was the
# most accurate plan setting on followers (highd_interaction, short runs: 14 % below the same model
# without the plan, 6 seeds); the default with its gain is lower still (3.12 against 3.62 m, 3 seeds),
# and moves followers back by 10 m under a braking plan where this moves them by 3 m.
#   epn-train experiment=plan_deviation data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: plan_deviation
model:
  kl_weight: 0.1                # default 0.01 (the paper's weight 1 in metres): the posterior then carries the future alone
  net:
    plan_frame: ego_deviation   # default target (paper)
    plan_fusion: grid_direct    # default grid (paper)
    plan_gain: false            # default true; as measured before the gain existed

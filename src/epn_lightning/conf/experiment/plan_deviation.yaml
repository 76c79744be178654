# @package _global_
# EPN with the plan read as the ego's deviation from its own constant velocity through the plan LSTM:
# a conditional CVAE, plan_frame=ego_deviation, the plan LSTM's state also fused directly, and no plan
# gain (the plan acts through the paper's plan encoder instead). How it compares with the default and
# with the same model without the plan: docs/results.md, "Does the ego's plan help (recorded plans)?"
# (subsection "What the plan could add, and a plan input that EPN uses").
#   epn-train experiment=plan_deviation data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: plan_deviation
model:
  kl_weight: 0.1                # default 0.01 (the paper's weight 1 in metres): the posterior then carries the future alone
  net:
    plan_frame: ego_deviation   # default target (paper)
    plan_fusion: grid_direct    # default grid (paper)
    plan_gain: false            # default true; off, as the setting was measured before the gain existed
    plan_conditioning: paper    # default causal; every target sees the plan, as the setting was measured
    newell_reaction_fixed: false # default true; off, as the setting was measured before the reaction existed
    krauss_headroom_mps: 0.0    # default 1.5 (unused without the reaction)
    reaction_free_path: prior   # default network, which paper conditioning refuses

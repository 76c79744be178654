# @package _global_
# EPN with the settings under which its ego plan acts causally: a conditional CVAE, the plan as the
# gap to the target's prior, the plan LSTM's state also fused directly, and the Newell car-following
# prior (a follower repeats the ego's plan net.newell_delay_s later). What it does to accuracy and to a
# braking plan: docs/results.md, "Does the ego's plan help (recorded plans)?" (subsection "A
# car-following prior"); with plan_conditioning=causal: "Are the what-if answers causal?". Made for
# congested traffic such as the simulated highd_interaction preset:
#   epn-train experiment=plan_informed data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...); without the plan it is refused.
task_name: plan_informed
model:
  kl_weight: 0.1             # default 0.01 (the paper's weight 1 in metres): the posterior then carries the future alone
  net:
    residual_prior: newell   # default lane_keeping
    plan_frame: residual     # default target (paper)
    plan_fusion: grid_direct # default grid (paper)
    plan_gain: false         # default true; off, as the setting was measured before the gain existed (the Newell prior is the plan's path here)
    plan_conditioning: paper # default causal; every target sees the plan, as the setting was measured
    newell_reaction_fixed: false # default true; off, as the setting was measured before the reaction existed
    krauss_headroom_mps: 0.0    # default 1.5 (unused without the reaction)
    reaction_free_path: prior   # default network, which paper conditioning refuses

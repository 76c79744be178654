# @package _global_
# EPN with causal plan conditioning, the default from the counterfactual comparison until the
# Newell round (now time_causal with Newell's reaction): only a target that can react to the ego's
# plan (the ego ahead of it at t, the plan entering its lane) sees the plan; every other target sees
# the ego's constant-velocity extrapolation (models/plan/causal.py). The candidate `causal` of
# docs/results.md, "Are the what-if answers causal?":
#   epn-train experiment=causal data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: causal
model:
  net:
    plan_conditioning: causal   # the default from the counterfactual comparison to the Newell round (default time_causal)
    newell_reaction_fixed: false  # as it was measured (default true)

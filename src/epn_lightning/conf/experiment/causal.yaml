# @package _global_
# EPN with causal plan conditioning, the default since the counterfactual comparison (this file
# states it explicitly, for the commands that name it): only a target that can react to the ego's
# plan (the ego ahead of it at t, the plan entering its lane) sees the plan; every other target sees
# the ego's constant-velocity extrapolation (models/plan/causal.py). The candidate `causal` of
# docs/results.md, "Are the what-if answers causal?":
#   epn-train experiment=causal data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: causal
model:
  net:
    plan_conditioning: causal   # the default since the counterfactual comparison (model=epn_paper: every target sees the plan)

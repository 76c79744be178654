# @package _global_
# experiment=plan_informed (the Newell car-following prior, the plan as the gap to it, fused
# directly) with causal plan conditioning: the candidate `causal_informed` of docs/results.md,
# "Are the what-if answers causal?":
#   epn-train experiment=causal_informed data=highd_interaction
defaults:
  - plan_informed
  - _self_
task_name: causal_informed
model:
  net:
    plan_conditioning: causal   # plan_informed sets paper (as it was measured)

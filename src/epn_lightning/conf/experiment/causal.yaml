# @package _global_
# EPN with causal plan conditioning, the default from the counterfactual comparison to the
# safe-speed round (model=epn is time-causal since): only a target that can react to the ego's
# plan (the ego ahead of it at t, the plan entering its lane) sees the plan; every other target sees
# the ego's constant-velocity extrapolation (models/plan/causal.py), and the plan gain reads the
# ego's deviation only. The candidate `causal` of docs/results.md, "Are the what-if answers causal?":
#   epn-train experiment=causal data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: causal
model:
  net:
    plan_conditioning: causal   # default time_causal (model=epn_paper: every target sees the plan)
    plan_gain_signal: deviation # default both
    reaction_model: newell      # default krauss (unused under deviation)
    plan_gain: true             # default false: the learnt gain on the ego's deviation, as measured
    newell_reaction_fixed: false  # default true
    krauss_headroom_mps: 0.0    # default 1.5 (unused without Krauss's reaction)
    reaction_free_path: prior   # default network, which causal conditioning refuses

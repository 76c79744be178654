# @package _global_
# EPN whose plan reaches the prediction only through Krauss's car-following reaction, at gain 1:
# time-causal like the default (step h reads the plan up to h - 1 step), no learnt plan gain, and
# the follower's free path with 1.5 m/s of headroom. The networks learn everything but the
# reaction from the history; the what-if answer for a follower is the rule's. The candidate R of
# docs/results.md, "A free path with headroom, and the reaction alone" (not the default: its
# validation error on ngsim_interaction was above the bound):
#   epn-train experiment=causal_rule data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: causal_rule
model:
  net:
    plan_gain: false            # default true: no learnt gain on the plan
    newell_reaction_fixed: true # default false: the reaction added at gain 1
    krauss_headroom_mps: 1.5    # default 0: a held follower would go up to 1.5 m/s faster

# @package _global_
# EPN whose plan reaches the prediction only through Krauss's car-following reaction, at gain 1:
# time-causal like the default (step h reads the plan up to h - 1 step), no learnt plan gain, and
# the follower's free path the network's own prediction under the ego's constant velocity, with
# 1.5 m/s of headroom. The networks learn everything but the reaction from the history; the
# reaction to a plan is the rule's, from where the network expects the follower to go. The
# candidate RN of docs/results.md, "The network's own path as the reaction's free path":
#   epn-train experiment=causal_rule data=highd_interaction
# For a learned variant with the plan input (EPN, EPN (R), PCS-LSTM ...).
task_name: causal_rule
model:
  net:
    plan_gain: false            # default true: no learnt gain on the plan
    newell_reaction_fixed: true # default false: the reaction added at gain 1
    krauss_headroom_mps: 1.5    # default 0: a held follower would go up to 1.5 m/s faster
    reaction_free_path: network # default prior: the reaction holds back the network's own path

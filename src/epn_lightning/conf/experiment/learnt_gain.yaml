# @package _global_
# The default before rule Q (docs/results.md, "A braked ego's unseen wish"): time-causal EPN whose plan
# reaches the prediction through a learnt plan gain on two delayed signals, the ego's deviation and
# Krauss's reaction on the target's trajectory prior, with no reaction added at gain 1. Its followers
# react less to a what-if brake than SUMO's do. The candidate N5K of docs/results.md:
#   epn-train experiment=learnt_gain data=highd_interaction
task_name: learnt_gain
model:
  net:
    plan_gain: true              # default false: a learnt gain on the plan's delayed signals
    newell_reaction_fixed: false # default true: no reaction added at gain 1
    krauss_headroom_mps: 0.0     # default 1.5
    reaction_free_path: prior    # default network: the reaction holds back the trajectory prior

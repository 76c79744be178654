# @package _global_
# EPN whose plan reaches the prediction only through Krauss's car-following reaction, at gain 1:
# the default since rule Q (docs/results.md, "A braked ego's unseen wish"), stated here so that
# commands written for it keep their meaning. Time-causal (step h reads the plan up to h - 1
# step), no learnt plan gain, and the follower's free path the network's own prediction under the
# ego's constant velocity, with 1.5 m/s of headroom. The candidate RN of docs/results.md:
#   epn-train experiment=causal_rule data=highd_interaction
task_name: causal_rule
model:
  net:
    plan_gain: false            # the default: no learnt gain on the plan
    newell_reaction_fixed: true # the default: the reaction added at gain 1
    krauss_headroom_mps: 1.5    # the default: a held follower would go up to 1.5 m/s faster
    reaction_free_path: network # the default: the reaction holds back the network's own path

# @package _global_
# EPN with time-causal plan conditioning, its plan gain reading both the ego's delayed deviation and
# Krauss's safe-speed reaction to the plan (models/plan/gain.py, models/plan/krauss.py), that
# reaction holding back the network's own path with 1.5 m/s of headroom, trained with
# counterfactual augmentation:
# the scenes of the counterfactual roots named in data.counterfactual_mix, in every world (the
# untouched replay and each intervention), join the training split, so the model also sees plans
# that were imposed and the reactions SUMO simulated (data/counterfactual_mix.py). The roots must
# be of the training data's format and never the evaluation's scenes. The default roots are what
# `make simulate-counterfactual-train` writes (highD format, SUMO seeds 9 and 10):
#   make simulate-counterfactual-train
#   epn-train experiment=causal_mix data=highd_interaction
# NGSIM format: make simulate-counterfactual-train PRESET=ngsim-interaction, then
#   epn-train experiment=causal_mix data=ngsim_interaction \
#     data.counterfactual_mix=[data/sim/ngsim-interaction-counterfactual-9,data/sim/ngsim-interaction-counterfactual-10]
# Measured in docs/results.md, "Are the what-if answers causal?".
task_name: causal_mix
model:
  net:
    plan_conditioning: time_causal  # the default's network, stated: chosen in the Newell round (docs/results.md)
    plan_gain: true                 # default false: the learnt plan gain
    newell_reaction_fixed: false    # default true: the reaction through the gain only
    plan_gain_signal: both          # a second learnt gain on a car-following reaction
    reaction_model: krauss          # that reaction is Krauss's safe speed, one step late
    reaction_free_path: network     # as the default: it holds back the network's own path
    krauss_headroom_mps: 1.5        # as the default: which the follower would exceed by up to 1.5 m/s
data:
  counterfactual_mix:           # the counterfactual roots to mix in
    - ${paths.root_dir}/data/sim/highd-interaction-counterfactual-9
    - ${paths.root_dir}/data/sim/highd-interaction-counterfactual-10
  counterfactual_repeat: 8      # copies of each scene sample per epoch

# @package _global_
# EPN with causal plan conditioning (experiment=causal), trained with counterfactual augmentation:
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
defaults:
  - causal
task_name: causal_mix
data:
  counterfactual_mix:           # the counterfactual roots to mix in
    - ${paths.root_dir}/data/sim/highd-interaction-counterfactual-9
    - ${paths.root_dir}/data/sim/highd-interaction-counterfactual-10
  counterfactual_repeat: 8      # copies of each scene sample per epoch

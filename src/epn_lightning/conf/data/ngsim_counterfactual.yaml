# The bundled SIMULATED NGSIM-format counterfactual scenes (SUMO; `make simulate-counterfactual
# PRESET=ngsim-interaction` writes larger ones into data/sim/): the road and demand of
# ngsim_interaction, another SUMO seed (7, so no vehicle in common), 96 s, a saved state every
# 6 s with one ego. Each scene is played once untouched (world F/) and once per intervention on
# that ego (brake, hard_brake, accelerate, left, right; those the road allows and SUMO carried
# out), every other vehicle reacting as SUMO makes it; no position noise, so histories are equal.
# manifest.csv names the scenes (src/epn_lightning/data/counterfactual.py). Its ordinary samples
# are those of F/; an evaluation on it also writes the counterfactual block.
defaults: [ngsim, _self_]
root:                            # the package's sample_data/ngsim-counterfactual; data.root=DIR replaces it
  _target_: epn_lightning.data.datamodule.bundled_root
  dataset: ngsim-counterfactual
preprocess:
  split: [0.0, 0.5, 0.5]         # train : val : test by target vehicle: half to choose on, half to report

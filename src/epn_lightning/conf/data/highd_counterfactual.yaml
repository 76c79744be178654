# The bundled SIMULATED counterfactual scenes (SUMO; `make simulate-counterfactual` writes larger
# ones into data/sim/): the road and demand of highd_interaction, another SUMO seed (7, so no
# vehicle in common), 96 s, a saved state every 6 s with one ego per carriageway that has a
# same-lane leader and follower within 30 m. Each scene is played once untouched (world F/) and
# once per intervention on that ego (brake, hard_brake, accelerate, left, right), every other
# vehicle reacting as SUMO makes it; manifest.csv names the scenes
# (src/epn_lightning/data/counterfactual.py). Its ordinary samples are those of F/; an evaluation
# on it also writes the counterfactual block.
defaults: [highd, _self_]
root:                            # the package's sample_data/highd-counterfactual; data.root=DIR replaces it
  _target_: epn_lightning.data.datamodule.bundled_root
  dataset: highd-counterfactual
preprocess:
  split: [0.0, 0.5, 0.5]         # train : val : test by target vehicle: half to choose on, half to report

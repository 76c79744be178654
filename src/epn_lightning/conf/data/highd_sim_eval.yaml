# A larger SIMULATED highD-format recording for evaluation only: `make simulate-eval` writes it
# (SUMO, the bundled recording's road and traffic, 540 s instead of 270 s, another seed), then
# `epn-eval ckpt_path=... data=highd_sim_eval`. Every vehicle is a test vehicle (docs/guide.md,
# "The bundled recordings", gives its size against the bundled sample's test split).
defaults: [highd, _self_]
root: ${paths.root_dir}/data/sim/highd-eval   # where `make simulate-eval` writes it
preprocess:
  split: [0.0, 0.0, 1.0]         # train : val : test by vehicle: all test

# The bundled SIMULATED interaction-rich NGSIM-format recording (SUMO; `python -m
# epn_lightning.sim.simulate --preset ngsim-interaction` regenerates it): the bundled NGSIM road
# (5 main lanes, on-ramp merge into an auxiliary lane, off-ramp, a 5 -> 3 lane drop after the
# view), a peak that queues back from the lane drop, and 500 veh/h that brake hard in the view to
# 1-12 m/s and re-accelerate. 4.5 min recorded; what it holds: docs/guide.md, "The bundled recordings".
defaults: [ngsim, _self_]
root:                            # the package's sample_data/ngsim-interaction; data.root=DIR replaces it
  _target_: epn_lightning.data.datamodule.bundled_root
  dataset: ngsim-interaction

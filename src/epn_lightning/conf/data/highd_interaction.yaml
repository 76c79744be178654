# The bundled SIMULATED interaction-rich highD-format recording (SUMO; `python -m
# epn_lightning.sim.simulate --preset highd-interaction` regenerates it): the bundled highD road
# (3 + 3 lanes, 420 m in view), but after the view each carriageway takes an on-ramp and drops
# from 4 to 2 lanes, and demand rises above that bottleneck's capacity for a while, so queues and
# shock waves run back into the view; 150 veh/h per direction brake hard in the view to 1-12 m/s
# and re-accelerate. 3.5 min recorded; what it holds: docs/guide.md, "The bundled recordings".
defaults: [highd, _self_]
root:                            # the package's sample_data/highd-interaction; data.root=DIR replaces it
  _target_: epn_lightning.data.datamodule.bundled_root
  dataset: highd-interaction

# NGSIM (US-101, I-80) datamodule (preprocessing defaults in _base.yaml). Override e.g.
#   data.root=/data/ngsim data.preprocess.kinematics=smoothed; root: null = the bundled SIMULATED
#   sample, not real NGSIM.
defaults: [_base, _self_]
_target_: epn_lightning.data.datamodule.NGSIMDataModule
name: ngsim

# highD datamodule (preprocessing defaults in _base.yaml). Override e.g. data.root=/data/highD/data
#   data.preprocess.kinematics=smoothed; root: null = the bundled SIMULATED sample, not real highD.
defaults: [_base, _self_]
_target_: epn_lightning.data.datamodule.HighDDataModule
name: highd

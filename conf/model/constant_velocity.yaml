# conf/model/constant_velocity.yaml — constant velocity baseline: no parameters, unimodal; evaluate with trainer.test, no fit
defaults: [_base, _self_]
variant: constant_velocity

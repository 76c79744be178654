# conf/model/constant_velocity.yaml — constant velocity baseline: no parameters, unimodal; evaluate with trainer.test, no fit
defaults: [_base, _self_]
variant: constant_velocity
label: Constant velocity
row: 7  # position in Table 4 and the report tables
inputs: {speed: false, accel: false, plan: false}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.RuleHead
  rule: constant_velocity
protocol: unimodal

# conf/model/lane_keeping.yaml — lane keeping baseline: lateral position held, longitudinal constant velocity
# from a least-squares fit over the last second; no parameters, unimodal
defaults: [_base, _self_]
variant: lane_keeping
label: Lane keeping
row: 10  # position in Table 4 and the report tables
inputs: {speed: false, accel: false, plan: false}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.RuleHead
  rule: lane_keeping
protocol: unimodal

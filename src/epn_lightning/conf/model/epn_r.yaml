# conf/model/epn_r.yaml — EPN (R): CVAE endpoints without correction, best of k = 6
defaults: [_base, _self_]
variant: epn_r
label: "EPN (R)"
row: 5  # position in Table 4 and the report tables
inputs: {speed: true, accel: true, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.EndpointHead
  correction: false
protocol: best_of_k

# conf/model/epn.yaml — EPN, paper §IV: CVAE endpoints + correction, best of k = 6
defaults: [_base, _self_]
variant: epn
label: EPN
row: 6  # position in Table 4 and the report tables
inputs: {speed: true, accel: true, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.EndpointHead
  correction: true
protocol: best_of_k

# conf/model/epn_no_plan.yaml — EPN without the ego-plan tensor t_plan, best of k = 6
defaults: [_base, _self_]
variant: epn_no_plan
label: "EPN (no plan)"
row: 9  # position in Table 4 and the report tables
inputs: {speed: true, accel: true, plan: false}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.EndpointHead
  correction: true
protocol: best_of_k

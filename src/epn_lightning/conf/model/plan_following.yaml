# conf/model/plan_following.yaml — plan following baseline: a follower (the ego directly ahead in its lane,
# less than net.follower_gate_lateral_m beside it) drives an IDM car-following rollout behind the ego's plan;
# every other target is lane keeping.
# No parameters, unimodal.
defaults: [_base, _self_]
variant: plan_following
label: "Plan following (IDM)"
row: 11  # position in Table 4 and the report tables
inputs: {speed: false, accel: false, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.RuleHead
  rule: plan_following
protocol: unimodal

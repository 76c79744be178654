# conf/model/newell_following.yaml — Newell following baseline: a follower (the ego directly ahead in
# its lane, less than net.follower_gate_lateral_m beside it) repeats the ego's planned longitudinal motion net.newell_delay_s later (Newell's
# simplified car-following model, 2002), keeping its lateral position; every other target is lane
# keeping. The same rule is EPN's trajectory prior with model.net.residual_prior=newell (there the
# lateral velocity also decays with net.lateral_decay_s instead of stopping at once).
# No parameters, unimodal.
defaults: [_base, _self_]
variant: newell_following
label: "Newell following"
row: 12  # position in Table 4 and the report tables
inputs: {speed: false, accel: false, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.RuleHead
  rule: newell_following
protocol: unimodal

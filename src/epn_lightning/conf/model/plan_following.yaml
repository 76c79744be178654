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
baseline:
  fit_window_s: 1.0       # current speed = least-squares slope over this much history
  idm:                    # Intelligent Driver Model (Treiber et al. 2000), textbook motorway values
    max_accel_mps2: 1.0         # a
    comfortable_decel_mps2: 1.5 # b
    min_gap_m: 2.0              # s0, bumper to bumper at standstill
    time_headway_s: 1.5         # T
    exponent: 4.0               # delta
    vehicle_length_m: 5.0       # the ego's length: gap = centre distance - this
    min_desired_speed_mps: 1.0  # desired speed = the follower's current speed, at least this

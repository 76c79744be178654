# conf/model/lane_keeping.yaml — lane keeping baseline: lateral position held, longitudinal constant velocity
# from a least-squares fit over the last second; no parameters, unimodal
defaults: [_base, _self_]
variant: lane_keeping
baseline:
  fit_window_s: 1.0       # least-squares velocity over this much history (6 positions at 5 Hz)

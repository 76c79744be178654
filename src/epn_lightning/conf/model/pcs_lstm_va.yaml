# conf/model/pcs_lstm_va.yaml — PCS-LSTM (V+A): + speed and acceleration streams, most likely of 6
defaults: [_base, _self_]
variant: pcs_lstm_va
label: "PCS-LSTM (V+A)"
row: 3  # position in Table 4 and the report tables
inputs: {speed: true, accel: true, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.ManeuverHead
protocol: most_likely

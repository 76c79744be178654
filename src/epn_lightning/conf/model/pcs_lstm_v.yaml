# conf/model/pcs_lstm_v.yaml — PCS-LSTM (V): + speed stream, most likely of 6
defaults: [_base, _self_]
variant: pcs_lstm_v
label: "PCS-LSTM (V)"
row: 2  # position in Table 4 and the report tables
inputs: {speed: true, accel: false, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.ManeuverHead
protocol: most_likely

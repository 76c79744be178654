# conf/model/pcs_lstm_vam.yaml — PCS-LSTM (V+A+M): the V+A model evaluated best of its 6 manoeuvre trajectories
defaults: [_base, _self_]
variant: pcs_lstm_vam
label: "PCS-LSTM (V+A+M)"
row: 4  # position in Table 4 and the report tables
inputs: {speed: true, accel: true, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.ManeuverHead
protocol: best_of_k

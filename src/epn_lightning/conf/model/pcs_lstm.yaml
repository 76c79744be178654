# conf/model/pcs_lstm.yaml — PCS-LSTM (Table 4): CS-LSTM + ego plan, position only, manoeuvre decoder, most likely of 6
defaults: [_base, _self_]
variant: pcs_lstm
label: PCS-LSTM
row: 1  # position in Table 4 and the report tables
inputs: {speed: false, accel: false, plan: true}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.ManeuverHead
protocol: most_likely

# conf/model/cs_lstm.yaml — CS-LSTM baseline: position only, no plan, manoeuvre decoder, most likely of 6
defaults: [_base, _self_]
variant: cs_lstm
label: CS-LSTM
row: 8  # position in Table 4 and the report tables
inputs: {speed: false, accel: false, plan: false}  # encoded streams; plan = the ego-plan tensor t_plan
head:
  _target_: epn_lightning.models.heads.ManeuverHead
protocol: most_likely

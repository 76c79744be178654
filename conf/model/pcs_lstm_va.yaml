# conf/model/pcs_lstm_va.yaml — PCS-LSTM (V+A): + speed and acceleration streams, most likely of 6
defaults: [_base, _self_]
variant: pcs_lstm_va

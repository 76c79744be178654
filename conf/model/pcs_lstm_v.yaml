# conf/model/pcs_lstm_v.yaml — PCS-LSTM (V): + speed stream, most likely of 6
defaults: [_base, _self_]
variant: pcs_lstm_v

# conf/model/pcs_lstm.yaml — PCS-LSTM (Table 4): CS-LSTM + ego plan, position only, manoeuvre decoder, most likely of 6
defaults: [_base, _self_]
variant: pcs_lstm

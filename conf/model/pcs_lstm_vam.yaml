# conf/model/pcs_lstm_vam.yaml — PCS-LSTM (V+A+M): the V+A model evaluated best of its 6 manoeuvre trajectories
defaults: [_base, _self_]
variant: pcs_lstm_vam

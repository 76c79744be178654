# conf/model/cs_lstm.yaml — CS-LSTM baseline: position only, no plan, manoeuvre decoder, most likely of 6
defaults: [_base, _self_]
variant: cs_lstm

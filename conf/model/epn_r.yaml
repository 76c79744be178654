# conf/model/epn_r.yaml — EPN (R): CVAE endpoints without correction, best of k = 6
defaults: [_base, _self_]
variant: epn_r

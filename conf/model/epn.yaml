# conf/model/epn.yaml — EPN, paper §IV: CVAE endpoints + correction, best of k = 6
defaults: [_base, _self_]
variant: epn

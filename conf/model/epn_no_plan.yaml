# conf/model/epn_no_plan.yaml — EPN without the ego-plan tensor t_plan, best of k = 6
defaults: [_base, _self_]
variant: epn_no_plan

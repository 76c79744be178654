# @package _global_
# The paper's ablation study (Table 4) plus baselines, as one sweep:
#   epn-train --multirun experiment=ablation data=ngsim
# Every job trains and tests on the same data and seed; the sweep directory then holds
# table4.md/.csv, table1.md and rmse_over_horizon.png (see epn-report). Several seeds:
#   epn-train --multirun experiment=ablation seed=42,1,2   (adds seeds.md/.csv: mean ± std per variant)
task_name: ablation
hydra:
  sweeper:
    params:
      model: glob(*,exclude=_*)   # every conf/model/<variant>.yaml: the Table 4 variants and the baselines

# Primary config of `epn-prepare` (python -m epn_lightning.prepare): build the sample cache.
#   epn-prepare data=ngsim data.root=/data/ngsim paths.cache_dir=/scratch/epn
# Paths come from conf/paths/ as for epn-train and epn-eval, so all three find the same cache
# ($EPN_CACHE_DIR, else $EPN_ROOT/.cache/epn, else .cache/epn under the starting directory).
defaults:
  - data: highd            # highd | ngsim (root: null = the bundled SIMULATED sample)
  - paths: default
  - _self_

hydra:
  run:
    dir: ${paths.log_dir}/prepare/${data.name}/${now:%Y-%m-%d_%H-%M-%S}   # Hydra's log of this run
  job:
    chdir: false

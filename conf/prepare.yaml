# Primary config of `epn-prepare` (python -m epn_lightning.prepare): build the sample cache.
#   epn-prepare data=ngsim data.root=/data/ngsim paths.cache_dir=/scratch/epn
defaults:
  - data: highd            # highd | ngsim (root: null = the bundled SIMULATED sample)
  - _self_

paths:
  root_dir: ${oc.env:EPN_ROOT,${hydra:runtime.cwd}}   # as conf/paths/default.yaml (data=highd_sim_eval's root)
  # Preprocessed samples (.npz) and prepare_summary.json: $EPN_CACHE_DIR if set, else
  # .cache/epn under the directory epn-prepare was started from (same key as conf/paths/).
  cache_dir: ${oc.env:EPN_CACHE_DIR,${hydra:runtime.cwd}/.cache/epn}

hydra:
  run:
    dir: outputs/prepare/${data.name}/${now:%Y-%m-%d_%H-%M-%S}   # Hydra's log of this run
  job:
    chdir: false

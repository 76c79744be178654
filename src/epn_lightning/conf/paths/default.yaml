# Where things go. Override any of them on the command line, e.g. paths.cache_dir=/scratch/epn.
root_dir: ${oc.env:EPN_ROOT,${epn_launch_dir:}}   # default: the directory the command starts from
cache_dir: ${oc.env:EPN_CACHE_DIR,${paths.root_dir}/.cache/epn}   # preprocessed samples (.npz)
log_dir: ${paths.root_dir}/outputs                                 # run directories
output_dir: ${hydra:runtime.output_dir}                            # this run's directory

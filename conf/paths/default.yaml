# The only place (with hydra/) that uses ${hydra:...}; everything else refers to paths.*.
output_dir: ${hydra:runtime.output_dir}
cache_dir: ${oc.env:XDG_CACHE_HOME,${oc.env:HOME}/.cache}/tau

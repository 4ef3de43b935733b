# One file decides paths. Environment variables override the defaults.
root_dir: ${ns_root:}
# ../shared/data beside the repository (real meshes, PCPNet files, scans); optional.
shared_data_dir: ${oc.env:NORMALSTITCH_SHARED_DATA,${paths.root_dir}/../shared/data}
# generated clouds are cached here, keyed by their parameters
cache_dir: ${oc.env:NORMALSTITCH_CACHE,${paths.root_dir}/.cache}
log_dir: ${paths.root_dir}/outputs
output_dir: ${hydra:runtime.output_dir}

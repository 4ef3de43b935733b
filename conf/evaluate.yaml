# python -m normalstitch.evaluate ckpt=PATH data=meshes   (data: synthetic | meshes | pcpnet)
# Evaluates the network and the classical baselines on the same clouds, in one run, and writes
# the paper's table layout (Markdown + CSV), timings and error renders to the run directory.
defaults:
  - paths: default
  - inference: default   # the settings shared with predict (conf/inference/default.yaml)
  - data: synthetic
  - variants: null    # `variants=stitching`: conf/variants/stitching.yaml
  - _self_

data:
  # all six held-out analytic shapes (data=synthetic or mixed; the training default is two)
  val_shapes: [ellipsoid, capsule, box_union, octahedron, star_smooth, paraboloid]

split: test           # which source to score: test (data=pcpnet: the test list; a data config
                      # without a test source, synthetic/meshes/mixed, falls back to val) | val
network: true         # false: baselines only (no checkpoint needed)
baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]
                      # classical baselines by name, <pca|jet>_<small|medium|large> (18, 112, 450
                      # neighbours) or <pca|jet>_k<count>, as callbacks.stitch_eval.baselines
                      # names them; null or [] for none
# Several network columns from ONE network pass per cloud: the `variants` group
# (conf/variants/*.yaml, `variants=stitching`), or inline
#   '+variants={select: {strategy: select, refine: none}, mean_auto: {strategy: mean, refine: auto}}'
# (each unset key falls back to the inference settings); absent: one column "ours".
# Parallel or split evaluation: `shard=0/2` scores shapes 0, 2, 4, ... (run `shard=1/2` beside
# it), then `merge=[DIR_A,DIR_B]` writes the tables of both runs into this run's directory.
shard: null
merge: null
renders: true          # PNG angle-error renders, expert weights, histogram
max_render_shapes: 6
output_dir: ${hydra:runtime.output_dir}
task_name: evaluate

hydra:
  run:
    dir: ${paths.log_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false

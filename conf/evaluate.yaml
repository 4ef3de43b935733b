# python -m normalstitch.evaluate ckpt=PATH data=meshes   (data: synthetic | meshes | pcpnet)
# Evaluates the network and the classical baselines on the same clouds, in one run, and writes
# the paper's table layout (Markdown + CSV), timings and error renders to the run directory.
defaults:
  - paths: default
  - data: synthetic
  - variants: null    # `variants=stitching`: conf/variants/stitching.yaml
  - _self_

data:
  # all six held-out analytic shapes (data=synthetic or mixed; the training default is two)
  val_shapes: [ellipsoid, capsule, box_union, octahedron, star_smooth, paraboloid]

ckpt: null            # null: the model shipped with the package; or a path, or a shipped name (fast)
split: test           # which source to score: test (data=pcpnet: the test list; a data config
                      # without a test source, synthetic/meshes/mixed, falls back to val) | val
network: true         # false: baselines only (no checkpoint needed)
# classical baselines by name, <pca|jet>_<small|medium|large> (18, 112, 450 neighbours) or
# <pca|jet>_k<count>, as callbacks.stitch_eval.baselines names them; null or [] for none
baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]
patch_size: null
overlap: null
num_patches: null
patch_mode: null      # euclidean | geodesic (null: the checkpoint's; euclidean if it has none)
batch_size: 64
sigma: null
strategy: null        # select | mean (null: the checkpoint's)
refine: null          # none | plane | jet | auto, or {mode: ..., threshold: ...} (null: the checkpoint's)
# Several network columns from ONE network pass per cloud: the `variants` group
# (conf/variants/*.yaml, `variants=stitching`), or inline
#   '+variants={select: {strategy: select, refine: none}, mean_auto: {strategy: mean, refine: auto}}'
# (each unset key falls back to the settings above); absent: one column "ours".
device: null
seed: 0
qst_points: null      # QST subsample per patch (0 = all K; null: the checkpoint's)
precision: null       # "32" | bf16 | auto (null: the checkpoint's)
fit_head: null        # false: a fit-head checkpoint stitches its network's own normals (null: the checkpoint's)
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

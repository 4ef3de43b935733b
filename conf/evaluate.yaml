# python -m normalstitch.evaluate ckpt=PATH data=meshes   (data: synthetic | meshes | pcpnet)
# Evaluates the network and the classical baselines on the same clouds, in one run, and writes
# the paper's table layout (Markdown + CSV), timings and error renders to the run directory.
defaults:
  - paths: default
  - data: synthetic
  - _self_

ckpt: null            # null: the model shipped with the package
split: val            # which source of the data config to evaluate: val | test
network: true         # false: baselines only (no checkpoint needed)
baselines:
  methods: [pca, jet]
  scales: [small, medium, large]     # 18, 112, 450 neighbours
patch_size: null
overlap: null
num_patches: null
batch_size: 64
sigma: null
strategy: null
device: null
seed: 0
qst_points: null      # QST subsample per patch (0 = all K; null: the checkpoint's)
precision: null       # "32" | bf16 | auto (null: the checkpoint's)
renders: true          # PNG angle-error renders, expert weights, histogram
max_render_shapes: 6
output_dir: ${hydra:runtime.output_dir}
task_name: evaluate

hydra:
  run:
    dir: ${paths.log_dir}/evaluate/${now:%Y-%m-%d_%H-%M-%S}
  job:
    chdir: false

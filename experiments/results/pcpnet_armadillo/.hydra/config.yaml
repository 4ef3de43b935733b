paths:
  root_dir: ${ns_root:}
  shared_data_dir: ${oc.env:NORMALSTITCH_SHARED_DATA,${paths.root_dir}/../shared/data}
  cache_dir: ${oc.env:NORMALSTITCH_CACHE,${paths.root_dir}/.cache}
  log_dir: ${paths.root_dir}/outputs
  output_dir: ${hydra:runtime.output_dir}
data:
  _target_: normalstitch.data.datamodule.PatchDataModule
  points_per_shape: 100000
  eval_points: 5000
  patch_size: 256
  num_patches: null
  overlap: 12
  val_num_patches: null
  batch_size: 128
  val_batch_size: 256
  patches_per_shape: 3840
  augment_rotation: false
  num_workers: 0
  seed: ${seed}
  val_seed: 1042
  cache_dir: ${paths.cache_dir}
  train_shapes:
  - sphere
  - cylinder
  - cone
  - torus
  - box
  - icosahedron
  - star_sharp
  - sheet
  val_shapes:
  - ellipsoid
  - capsule
  - box_union
  - octahedron
  - star_smooth
  - paraboloid
  train_categories:
  - none
  - low
  - med
  - high
  val_categories:
  - none
  - low
  - med
  - high
  - gradient
  - stripes
  train_source:
    _target_: normalstitch.data.sources.MeshSource
    root: ${paths.shared_data_dir}/meshes/train
    split: train
    num_points: ${data.points_per_shape}
    categories: ${data.train_categories}
    eval_points: ${data.eval_points}
    seed: ${data.seed}
    cache_dir: ${data.cache_dir}
  pcpnet_root: ${paths.shared_data_dir}/pcpnet
  list_file: trainingset_no_noise.txt
  skip_missing: true
  val_source:
    _target_: normalstitch.data.sources.PCPNetSource
    root: ${data.pcpnet_root}
    list_file: ${data.list_file}
    eval_points: ${data.eval_points}
    skip_missing: ${data.skip_missing}
  test_source:
    _target_: normalstitch.data.sources.PCPNetSource
    root: ${data.pcpnet_root}
    list_file: ${data.list_file}
    eval_points: ${data.eval_points}
    skip_missing: ${data.skip_missing}
ckpt: null
split: val
network: true
baselines:
  methods:
  - pca
  - jet
  scales:
  - small
  - medium
  - large
patch_size: null
overlap: null
num_patches: null
batch_size: 64
sigma: null
strategy: null
device: null
seed: 0
qst_points: null
precision: null
renders: true
max_render_shapes: 6
output_dir: ${hydra:runtime.output_dir}
task_name: evaluate

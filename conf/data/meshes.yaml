# Real meshes from ../shared/data/meshes (train/ and val/ splits), sampled like PCPNet
# (area-weighted points, face normals as ground truth), with the protocol's categories.
defaults:
  - base
  - _self_

train_source:
  _target_: normalstitch.data.sources.MeshSource
  root: ${paths.shared_data_dir}/meshes/train
  split: train
  num_points: ${data.points_per_shape}
  categories: ${data.train_categories}
  eval_points: ${data.eval_points}
  seed: ${data.seed}
  cache_dir: ${data.cache_dir}

val_source:
  _target_: normalstitch.data.sources.MeshSource
  root: ${paths.shared_data_dir}/meshes/val
  split: val
  num_points: ${data.points_per_shape}
  categories: ${data.val_categories}
  eval_points: ${data.eval_points}
  seed: ${data.val_seed}
  cache_dir: ${data.cache_dir}

test_source: null          # null: test on the validation shapes

# The real PCPNet benchmark files (../shared/data/pcpnet, or a full copy of the dataset)
# for validation/testing; training on the meshes' train split (the PCPNet training clouds
# are not all available here).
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

pcpnet_root: ${paths.shared_data_dir}/pcpnet
list_file: testset_all.txt   # a file in <pcpnet_root>/lists/ (or a path)
# true: shapes of the list whose files are absent are skipped with a warning (the shared
# folder holds only armadillo100k: `data.list_file=trainingset_no_noise.txt
# data.skip_missing=true` evaluates on it); false: a clear error names them.
skip_missing: false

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

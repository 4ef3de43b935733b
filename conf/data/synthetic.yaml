# Default data: analytic shapes with exact normals (no downloads). Training mirrors the
# PCPNet training set (clean + three white-noise levels); validation uses DIFFERENT shapes,
# a different seed and all six protocol categories.
defaults:
  - base
  - _self_

train_source:
  _target_: normalstitch.data.sources.SyntheticSource
  shapes: ${data.train_shapes}
  num_points: ${data.points_per_shape}
  categories: ${data.train_categories}
  eval_points: ${data.eval_points}
  seed: ${data.seed}
  cache_dir: ${data.cache_dir}

val_source:
  _target_: normalstitch.data.sources.SyntheticSource
  shapes: ${data.val_shapes}
  num_points: ${data.points_per_shape}
  categories: ${data.val_categories}
  eval_points: ${data.eval_points}
  seed: ${data.val_seed}
  cache_dir: ${data.cache_dir}

test_source: null          # null: test on the validation shapes

# Real meshes and analytic shapes together: what trains the shipped default model
# (`+experiment=default_model`, `+experiment=default_model_v2`). Training: every mesh of
# meshes/train plus the analytic shapes that are not validation shapes, in all six protocol
# categories (clean, three noise levels, both density variants). The analytic `box` and
# `torus` are left out: meshes/train has parts of the same names (shape names key caches
# and metrics, so they must be unique). Validation during training: the parts of
# `val_sources` (held-out analytic shapes by default; a preset may add a `meshes` part,
# e.g. a few meshes/val clouds, or switch a part off with null).
defaults:
  - base
  - _self_

train_categories: [none, low, med, high, gradient, stripes]
train_shapes: [sphere, cylinder, cone, cube, icosahedron, star_sharp, sheet, plane, helix]
val_shapes: [ellipsoid, capsule, box_union, octahedron, star_smooth, paraboloid]
# validation clouds may be smaller than training clouds (a cheaper monitor)
val_points_per_shape: ${data.points_per_shape}

train_source:
  _target_: normalstitch.data.sources.CombinedSource
  sources:
    - _target_: normalstitch.data.sources.MeshSource
      root: ${paths.shared_data_dir}/meshes/train
      split: train
      num_points: ${data.points_per_shape}
      categories: ${data.train_categories}
      eval_points: ${data.eval_points}
      seed: ${data.seed}
      cache_dir: ${data.cache_dir}
    - _target_: normalstitch.data.sources.SyntheticSource
      shapes: ${data.train_shapes}
      num_points: ${data.points_per_shape}
      categories: ${data.train_categories}
      eval_points: ${data.eval_points}
      seed: ${data.seed}
      cache_dir: ${data.cache_dir}

val_sources:
  analytic:
    _target_: normalstitch.data.sources.SyntheticSource
    shapes: ${data.val_shapes}
    num_points: ${data.val_points_per_shape}
    categories: ${data.val_categories}
    eval_points: ${data.eval_points}
    seed: ${data.val_seed}
    cache_dir: ${data.cache_dir}
  meshes: null
val_source:
  _target_: normalstitch.data.sources.CombinedSource
  sources: ${oc.dict.values:data.val_sources}

test_source: null          # null: test on the validation shapes

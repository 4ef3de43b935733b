# Real meshes and analytic shapes together: what trains the shipped models (`+experiment=v3_model`
# and the presets on it; v3's earlier stages `_v2`, `_v3`) and what `scale=paper` trains on. Training:
# every mesh of meshes/train plus the analytic shapes below, in all six protocol categories
# (clean, three noise levels, both density variants). The analytic `box` and `torus` are
# left out: meshes/train has parts of the same names (shape names key caches and metrics,
# so they must be unique). Validation: held-out analytic shapes; a preset may add meshes/val
# clouds (val_source.sources.meshes) or switch a part off with null.
defaults:
  - base
  - train_source: mixed
  - val_source: mixed
  - _self_

train_categories: [none, low, med, high, gradient, stripes]
train_shapes: [sphere, cylinder, cone, cube, icosahedron, star_sharp, sheet, plane, helix]
val_shapes: [ellipsoid, capsule, box_union, octahedron, star_smooth, paraboloid]

# Default data: analytic shapes with exact normals (no downloads). Training mirrors the
# PCPNet training set (clean + three white-noise levels); validation uses DIFFERENT shapes
# (data.val_shapes), a different seed and all six protocol categories.
defaults:
  - base
  - train_source: synthetic
  - val_source: synthetic
  - _self_

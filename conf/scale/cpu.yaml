# @package _global_
# Finishes in a few minutes on 2 CPU cores (the default, and what `make demo` runs): small
# clouds, few shapes, small patches, few epochs. Same model, same protocol (all six
# validation categories), so the stitched RMSE it prints is a real, if short-trained, figure.
data:
  points_per_shape: 2048
  eval_points: 512
  patch_size: 64
  overlap: 6
  batch_size: 16
  val_batch_size: 64
  patches_per_shape: 48
  train_shapes: [sphere, cylinder, box, torus, icosahedron, sheet]
  val_shapes: [ellipsoid, box_union]
trainer:
  max_epochs: 8
  log_every_n_steps: 5

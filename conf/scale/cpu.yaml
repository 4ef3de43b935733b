# @package _global_
# Finishes in a few minutes on 2 CPU cores (the default, and what `make demo` runs): small
# clouds, small patches, few epochs (the shape lists are the data config's). Same model, same protocol (all six
# validation categories), so the stitched RMSE it prints is a real, if short-trained, figure.
data:
  points_per_shape: 2048
  eval_points: 512
  patch_size: 64
  overlap: 6
  batch_size: 16
  val_batch_size: 64
  patches_per_shape: 48
trainer:
  max_epochs: 8
  log_every_n_steps: 5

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

# Per-scale tables the presets pick from (the one home of sizes per scale):
sizes:
  # the paper's rows at this scale: the same K ratios 4:2:1 from K=64, and half the paper's
  # overlaps r = M K / N (6/12/16 on 2,048-point clouds, as the overlap above; K=128 was
  # too slow on 2 cores: experiments/README.md)
  paper_grid:
    large: {patch_size: 64, num_patches: 192, val_num_patches: [192, 384]}
    medium: {patch_size: 32, num_patches: 384, val_num_patches: [384, 1024]}
    small: {patch_size: 16, num_patches: 768, val_num_patches: [768, 1536]}
  lean:         # experiment/lean_sweep.yaml's columns; qst_points a quarter of K = 64
    plain: {qst_points: null, k: 20, qst_point_width: 1024}
    qst_quarter: {qst_points: 16, k: 20, qst_point_width: 1024}
    k16: {qst_points: null, k: 16, qst_point_width: 1024}
    narrow_qst: {qst_points: null, k: 20, qst_point_width: 256}
    lean: {qst_points: 16, k: 16, qst_point_width: 256}

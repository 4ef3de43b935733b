# @package _global_
# For tests: seconds on CPU. Tiny clouds and patches, a narrow network, one short epoch.
data:
  points_per_shape: 256
  eval_points: 64
  patch_size: 16
  overlap: 3
  batch_size: 8
  val_batch_size: 32
  patches_per_shape: 8
  val_categories: [none, high]
model:
  net:
    k: 6
    dilations: [1, 1, 2, 2]
    edge_channels: 8
    head_widths: [8, 8]
    qst_edge_widths: [8, 8]
    qst_point_width: 16
    qst_fc_widths: [16, 8]
    num_heads: 2
trainer:
  max_epochs: 1
  limit_train_batches: 2
  log_every_n_steps: 1

# Per-scale tables the presets pick from (the one home of sizes per scale):
sizes:
  paper_grid:   # N = 256, overlaps 3/6/8
    large: {patch_size: 32, num_patches: 24, val_num_patches: [24, 48]}
    medium: {patch_size: 16, num_patches: 48, val_num_patches: [48, 128]}
    small: {patch_size: 8, num_patches: 96, val_num_patches: [96, 192]}
  lean:
    plain: {qst_points: null, k: 6, qst_point_width: 16}
    qst_quarter: {qst_points: 4, k: 6, qst_point_width: 16}
    k16: {qst_points: null, k: 4, qst_point_width: 16}
    narrow_qst: {qst_points: null, k: 6, qst_point_width: 8}
    lean: {qst_points: 4, k: 4, qst_point_width: 8}

# @package _global_
# The paper's scale (GPU): PCPNet-sized clouds (100k points, 5,000 evaluated), the authors'
# patches per shape and batch sizes, a long schedule. The data config's own sizes are
# already the paper's; this file states the training length, and trains on the data that
# exists here (meshes/train + analytic shapes, data=mixed) unless the command names a data
# config: `scale=paper data=pcpnet data.pcpnet_root=DIR` trains on the PCPNet benchmark.
defaults:
  - override /data: mixed
trainer:
  max_epochs: 300
  check_val_every_n_epoch: 10

# Per-scale tables the presets pick from (the one home of sizes per scale):
sizes:
  paper_grid:   # the paper's patch sizes K and counts M on PCPNet clouds (N = 100k), its own
    large: {patch_size: 1024, num_patches: 1152, val_num_patches: [1152, 2304]}
    medium: {patch_size: 512, num_patches: 2304, val_num_patches: [2304, 6144]}
    small: {patch_size: 256, num_patches: 4608, val_num_patches: [4608, 9216]}
  lean:         # experiment/lean_sweep.yaml's columns; qst_points a quarter of K = 256
    plain: {qst_points: null, k: 20, qst_point_width: 1024}
    qst_quarter: {qst_points: 64, k: 20, qst_point_width: 1024}
    k16: {qst_points: null, k: 16, qst_point_width: 1024}
    narrow_qst: {qst_points: null, k: 20, qst_point_width: 256}
    lean: {qst_points: 64, k: 16, qst_point_width: 256}

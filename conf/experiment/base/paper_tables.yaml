# @package _global_
# The base of the paper's tables (the ablation columns, the patch sweep): the paper's select
# stitching without refinement, the PCA/Jet columns scored on the same validation clouds, and
# the patch size K and count M of one of the paper's rows. `grid.size` picks the row
# (large | medium | small: the paper's K = 1024 | 512 | 256); the numbers of each row are the
# active scale's (`sizes.paper_grid` in conf/scale/<scale>.yaml), so every preset built on
# this base runs at every scale. Override a single value as usual (`grid.size=small`, or
# `data.patch_size=96` to leave the table).
defaults:
  - override /stitch: paper
  - _self_

task_name: paper_tables
grid:
  size: large
  selected: ${sizes.paper_grid.${grid.size}}
data:
  patch_size: ${grid.selected.patch_size}
  num_patches: ${grid.selected.num_patches}
callbacks:
  stitch_eval:
    baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]

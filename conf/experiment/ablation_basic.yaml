# @package _global_
# Table "Effects of the basic network, multi-branch planar experts, and adaptive local
# feature aggregation", column "Ours (Basic)": residual DGCNN with one regression branch.
# The paper's setting K=1024, M=1152 is the `large` row of experiment/sizes.yaml
# (scaled down with `scale=cpu`, the default).
defaults:
  - sizes
  - override /stitch: paper   # the paper's select stitching, no refinement
  - _self_

task_name: ablation_basic
tags: [ablation, basic]
grid:
  size: large
callbacks:
  stitch_eval:  # the PCA/Jet columns of the paper's tables, on the same validation clouds
    baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]
model:
  net:
    variant: basic

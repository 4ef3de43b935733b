# @package _global_
# Ablation table, column "Ours (Multi-Branch + Aggregation)": the full network.
defaults:
  - sizes
  - override /stitch: paper   # the paper's select stitching, no refinement
  - _self_

task_name: ablation_aggregation
tags: [ablation, full]
grid:
  size: large
callbacks:
  stitch_eval:  # the PCA/Jet columns of the paper's tables, on the same validation clouds
    baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]
model:
  net:
    variant: full

# @package _global_
# The ablation table with both aggregation layers side by side (4 jobs): the paper's three
# columns plus "Multi-Branch + Aggregation" with the authors' layer, a full transformer
# encoder layer whose 2048-wide feed-forward block holds about 0.8 M of the authors'
# 1.94 M parameters (ours has no feed-forward by default; docs/model.md).
#
#   python -m normalstitch.train -m +experiment=ablation_authors [scale=paper trainer=gpu]
#   python -m normalstitch.report outputs/ablation_authors/multiruns/<date> --out ablation.md
#
# One job per `ablation_column` (one sweep key, not a product of variant x width, so no
# job trains a network without attention twice).
defaults:
  - sizes
  - override /stitch: paper   # the paper's select stitching, no refinement (as `ablation`)
  - _self_

task_name: ablation_authors
tags: [ablation, authors_attention]
grid:
  size: large
callbacks:
  stitch_eval:  # the PCA/Jet columns of the paper's tables, on the same validation clouds
    baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]
ablation_column: full_authors
ablation_columns:
  basic: {variant: basic, feedforward_dim: 0}
  multi_branch: {variant: multi_branch, feedforward_dim: 0}
  full: {variant: full, feedforward_dim: 0}
  full_authors: {variant: full, feedforward_dim: 2048}
model:
  net:
    variant: ${ablation_columns.${ablation_column}.variant}
    feedforward_dim: ${ablation_columns.${ablation_column}.feedforward_dim}
hydra:
  sweeper:
    params:
      ablation_column: basic,multi_branch,full,full_authors

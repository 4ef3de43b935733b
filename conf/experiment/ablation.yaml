# @package _global_
# The whole ablation table in one call: `python -m normalstitch.train -m +experiment=ablation`
# trains the three variants (3 jobs), then `python -m normalstitch.report <sweep dir>`.
# Each job equals the matching single preset (ablation_basic / _experts / _aggregation).
defaults:
  - sizes
  - override /stitch: paper   # the paper's select stitching, no refinement
  - _self_

task_name: ablation
tags: [ablation]
grid:
  size: large
callbacks:
  stitch_eval:  # the PCA/Jet columns of the paper's tables, on the same validation clouds
    baselines: [pca_small, pca_medium, pca_large, jet_small, jet_medium, jet_large]
hydra:
  sweeper:
    params:
      model.net.variant: basic,multi_branch,full

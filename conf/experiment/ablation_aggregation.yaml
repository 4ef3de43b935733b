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
model:
  net:
    variant: full

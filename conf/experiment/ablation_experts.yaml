# @package _global_
# Ablation table, column "Ours (Multi-Branch)": three planar experts, no aggregation layer.
defaults:
  - sizes
  - override /stitch: paper   # the paper's select stitching, no refinement
  - _self_

task_name: ablation_experts
tags: [ablation, multi_branch]
grid:
  size: large
model:
  net:
    variant: multi_branch

# @package _global_
# Table "The RMSE angle error and average running time with diff. sampling sizes and diff.
# numbers of patches": one model per patch size K (3 jobs); the patch count M only matters
# when stitching, so each job's validation stitches with both of its counts
# (`data.val_num_patches`, logged as `val/rmse_avg@M<count>` etc.) instead of retraining.
# `python -m normalstitch.train -m +experiment=patch_sweep`, then the report.
defaults:
  - sizes
  - override /stitch: paper   # the paper's select stitching, no refinement
  - _self_

task_name: patch_sweep
tags: [patch_sweep]
data:
  val_num_patches: ${grid.selected.val_num_patches}
hydra:
  sweeper:
    params:
      grid.size: large,medium,small

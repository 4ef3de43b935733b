# @package _global_
# Table "The RMSE angle error and average running time with diff. sampling sizes and diff.
# numbers of patches": one model per patch size K (3 jobs); the patch count M only matters
# when stitching, so each job's validation stitches with both of its row's counts
# (`data.val_num_patches`, logged as `val/rmse_avg@M<count>` etc.) instead of retraining.
#
#   python -m normalstitch.train -m +experiment=patch_sweep, then the report
defaults: [base/paper_tables, _self_]
task_name: patch_sweep
tags: [patch_sweep]
data:
  val_num_patches: ${grid.selected.val_num_patches}
callbacks:
  stitch_eval:
    baselines: []   # this table has no PCA/Jet columns
hydra:
  sweeper:
    params:
      grid.size: large,medium,small

# @package _global_
# The patch sizes K and patch counts M of the paper's tables, once per scale.
#
# Why a table here: `scale=cpu|paper` (conf/scale/) sets the sizes of a run (points per
# shape, shapes, epochs, batch); an experiment says *which of the paper's settings* it
# reproduces. The paper's K=1024/512/256 are named large/medium/small; each scale maps a
# name to real numbers (paper: the paper's own; cpu: the same K ratios 4:2:1 from the CPU
# scale's K=64, and half the paper's overlaps r = M K / N (6/12/16 on 2,048-point clouds,
# as the CPU scale's overlap 6; K=128 costs about 3.5 s per training step on 2 cores);
# tiny: seconds, for tests). `grid.size` picks the row, the
# active scale (`${hydra:runtime.choices.scale}`) picks the column, so every preset runs at
# both scales with no copies of files. A new scale adds one entry under `grid.table`.
#
# Used by the other presets through their defaults list; alone, `+experiment=sizes` trains
# the default model at the large size. Override a single value as usual
# (`grid.size=small`, or `data.patch_size=96` to leave the table entirely).
task_name: sizes
grid:
  size: large                         # large | medium | small (the paper's K = 1024 | 512 | 256)
  table:
    paper:                            # PCPNet clouds, N = 100k
      large: {patch_size: 1024, num_patches: 1152, val_num_patches: [1152, 2304]}
      medium: {patch_size: 512, num_patches: 2304, val_num_patches: [2304, 6144]}
      small: {patch_size: 256, num_patches: 4608, val_num_patches: [4608, 9216]}
    cpu:                              # counts for N = 2048 points per shape (the cpu scale's)
      large: {patch_size: 64, num_patches: 192, val_num_patches: [192, 384]}
      medium: {patch_size: 32, num_patches: 384, val_num_patches: [384, 1024]}
      small: {patch_size: 16, num_patches: 768, val_num_patches: [768, 1536]}
    tiny:                             # tests: N = 256, overlaps 3/6/8
      large: {patch_size: 32, num_patches: 24, val_num_patches: [24, 48]}
      medium: {patch_size: 16, num_patches: 48, val_num_patches: [48, 128]}
      small: {patch_size: 8, num_patches: 96, val_num_patches: [96, 192]}
  selected: ${grid.table.${hydra:runtime.choices.scale}.${grid.size}}

data:
  patch_size: ${grid.selected.patch_size}
  num_patches: ${grid.selected.num_patches}

# @package _global_
# The speed/accuracy frontier of the lean options (issue: inference at 0.10 ms per point):
# the plain network and each lean variant trained with the same schedule, seed and patches,
# validated with what inference will run (the lean options are model keys, saved in the
# checkpoint and used by training, validation and inference alike).
#
#   python -m normalstitch.train -m +experiment=lean_sweep [scale=paper trainer=gpu]
#   python -m normalstitch.report outputs/lean_sweep/multiruns/<date> --out lean.md
#
# The report's "Lean variants" table gives per-category RMSE, the end-to-end validation time
# per point (patch sets + network + stitching, on this scale's clouds) and the parameters;
# the ms per point at 100k points comes from each job's checkpoint with
# `benchmarks/inference_speed.py --ckpt <job>/checkpoints/last.ckpt`.
#
# One sweep key, `lean_variant`; each column names its model keys, per scale, since
# `qst_points` is a point count (a quarter of K: 16 of the CPU scale's 64, 64 of 256).
task_name: lean_sweep
tags: [lean_sweep]
lean_variant: plain
lean:
  table:
    cpu:
      plain: {qst_points: null, k: 20, qst_point_width: 1024}
      qst_quarter: {qst_points: 16, k: 20, qst_point_width: 1024}
      k16: {qst_points: null, k: 16, qst_point_width: 1024}
      narrow_qst: {qst_points: null, k: 20, qst_point_width: 256}
      lean: {qst_points: 16, k: 16, qst_point_width: 256}
    paper:
      plain: {qst_points: null, k: 20, qst_point_width: 1024}
      qst_quarter: {qst_points: 64, k: 20, qst_point_width: 1024}
      k16: {qst_points: null, k: 16, qst_point_width: 1024}
      narrow_qst: {qst_points: null, k: 20, qst_point_width: 256}
      lean: {qst_points: 64, k: 16, qst_point_width: 256}
    tiny:
      plain: {qst_points: null, k: 6, qst_point_width: 16}
      qst_quarter: {qst_points: 4, k: 6, qst_point_width: 16}
      k16: {qst_points: null, k: 4, qst_point_width: 16}
      narrow_qst: {qst_points: null, k: 6, qst_point_width: 8}
      lean: {qst_points: 4, k: 4, qst_point_width: 8}
  selected: ${lean.table.${hydra:runtime.choices.scale}.${lean_variant}}
model:
  net:
    variant: full
    qst_points: ${lean.selected.qst_points}
    k: ${lean.selected.k}
    qst_point_width: ${lean.selected.qst_point_width}
  inference:  # the checkpoint's inference default: the subsample it was trained with
    qst_points: ${lean.selected.qst_points}
hydra:
  sweeper:
    params:
      lean_variant: plain,qst_quarter,k16,narrow_qst,lean

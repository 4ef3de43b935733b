# @package _global_
# The speed/accuracy frontier of the lean options: the plain network and each lean variant
# trained with the same schedule, seed and patches, validated with what inference will run
# (the lean options are model keys, saved in the checkpoint and used by training,
# validation and inference alike).
#
#   python -m normalstitch.train -m +experiment=lean_sweep [scale=paper trainer=gpu]
#   python -m normalstitch.report outputs/lean_sweep/multiruns/<date> --out lean.md
#
# The report's "Lean variants" table gives per-category RMSE, the end-to-end validation time
# per point and the parameters; the ms per point at 100k points comes from each job's
# checkpoint with `benchmarks/inference_speed.py --ckpt <job>/checkpoints/last.ckpt`.
# One sweep key, `lean_variant`; each column's model keys are the active scale's
# (`sizes.lean` in conf/scale/<scale>.yaml), since `qst_points` is a point count.
task_name: lean_sweep
tags: [lean_sweep]
lean_variant: plain
lean:
  selected: ${sizes.lean.${lean_variant}}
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

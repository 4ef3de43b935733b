# @package _global_
# The learned fit (issue 30): the shipped v3 network, frozen, with a jet fit head on its
# per-point features (model.net.fit_head, docs/model.md). Only the head trains (18,658
# parameters; the backbone runs in eval mode without autograd: about 2 s per 32-patch step
# on one busy thread, against ~3.7 s for a full step, docs/model.md), starting from the
# hand-set guided fit and jet gate it reproduces when untrained.
# Same data mix as v3 (noisy categories weighted up), fresh seed 46.
#
#   python -m normalstitch.train +experiment=fit_head hydra.run.dir=outputs/fit_head
#
# Status (2026-12-17): run once, 4 of 8 epochs (stopped by hand); epoch 2 kept as
# experiments/results/fit_head/fit_head_e2.ckpt, not shipped: held out 10.22 against v3's
# 10.37 (-0.15 +- 0.16, experiments/results/README.md). Continue it with
# init_from=${paths.root_dir}/experiments/results/fit_head/fit_head_e2.ckpt.
#
# Monitor: two monitor meshes of meshes/val (cow, homer) in all six categories at the
# benchmark's 100,000 points, each scored on a seeded sample of 32 of its evaluation points
# (data.val_scored_points): a regression check, not a ranking (docs/stitching.md).
defaults:
  - default_model_v3
  - _self_

task_name: fit_head
tags: [fit_head, jet]
seed: 46
init_from: ${paths.root_dir}/src/normalstitch/pretrained/default.ckpt
data:
  val_points_per_shape: 100000
  val_scored_points: 32
  val_source:
    names: [cow, homer]
model:
  net:
    fit_head: jet
    fit_k: 16
    fit_iterations: 2       # the second fit's weights see the geometry relative to the first
    freeze_backbone: true
  loss:
    expert_weight: 0.0      # the frozen experts do not train
  optimizer:
    lr: 1.0e-3
  inference:                # what default.ckpt ships with (export --set ...)
    precision: auto
    refine:
      gate: jet
      threshold: 0.08
      gate_quantile: 0.25
trainer:
  max_epochs: 8
  max_time: "00:01:25:00"

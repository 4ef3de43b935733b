# @package _global_
# The next run: the learned fit (issue 30). The shipped v3 network, frozen, with a jet fit
# head on its per-point features (model.net.fit_head, docs/model.md). Only the head trains
# (18,658 parameters; the backbone runs in eval mode without autograd, about half the time
# of a full step: benchmarks/README.md), starting from the hand-set
# guided fit and jet gate it reproduces when untrained. v3's data mix, fresh seed 46. The
# monitor: cow and homer in all six categories at the benchmark's 100,000 points, each
# scored on a seeded sample of 32 of its evaluation points (data.val_scored_points): a
# regression check, not a ranking (docs/stitching.md).
#
#   python -m normalstitch.train +experiment=default_model_next hydra.run.dir=outputs/next
#
# Then unfreeze with a small learning rate: `model.net.freeze_backbone=false
# model.loss.expert_weight=1.0 model.optimizer.lr=1e-4 init_from=<the head's checkpoint>`.
# Candidates and their figures: experiments/results/README.md ("The learned fit").
# Shipped only if its meshes/val average (66 clouds, `python -m normalstitch.evaluate
# data=meshes`) beats v3's 12.31 with the same inference settings.
defaults: [default_model, _self_]

task_name: default_model_next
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
stitch:
  refine:                   # today's refinement defaults (conf/stitch/default.yaml)
    gate: jet
    threshold: 0.08
trainer:
  max_epochs: 8
  max_time: "00:01:25:00"

# @package _global_
# The recipe of the shipped default model since 2026-12-24 (src/normalstitch/pretrained/
# default.ckpt, "the learned fit on v3"), key for key (tests/test_experiments.py checks it
# against default.yaml's `config`; only the task name differs): the shipped v3 model frozen
# (pretrained/v3.ckpt: QST on all 256 points, k=20, the paper's overlap 12) with a jet fit
# head over each patch point's 64 nearest patch points (model.net.fit_head, docs/model.md
# "The fit head"). Only the head trains (18,658 parameters; the backbone runs in eval mode
# without autograd), starting from the hand-set guided fit and jet gate it reproduces when
# untrained. Seed 48: fresh clouds and patches. The monitor: cow and homer in all six
# categories at the benchmark's 100,000 points, each scored on a seeded sample of 32 of its
# evaluation points (data.val_scored_points): a regression check, not a ranking
# (docs/stitching.md). About 47 minutes on one CPU thread (3 epochs of 323 steps).
#
#   python -m normalstitch.train +experiment=default_model hydra.run.dir=outputs/default_model
#
# The shipped fast_fit model (pretrained/fast_fit.ckpt: the default of the morning of
# 2026-12-24, about half the time a point) is the same head on the lean network (fast_net):
# this preset with the overrides listed as `recipe_overrides` in pretrained/fast_fit.yaml
# (init_from fast_net.ckpt, QST on 64 points, k=16, overlap 8, 5 epochs; tests/test_experiments.py
# checks them against that file's config key for key). The shipped `fast` model is fast_fit's
# head moved onto the cloud (`python -m normalstitch.export fast_fit OUT.ckpt
# --cloud-fit-from-patch-head`, pretrained/fast.yaml).
#
# The next run starts from here with overrides (experiments/results/README.md, "The learned
# fit"): a wider fit (`model.net.fit_k=128`). The backbone unfrozen with a small rate
# (`model.net.freeze_backbone=false model.loss.expert_weight=1.0 model.optimizer.lr=1e-4
# init_from=<the head's checkpoint>`) was worse both times it was measured (on the 16- and
# the 64-neighbour head: "The second stage on the default"). A new default ships only if its meshes/val average
# (66 clouds, `python -m normalstitch.evaluate data=meshes`) beats the shipped one's with the
# same inference settings.
defaults: [v3_model, _self_]

task_name: default_model
tags: [fit_head, jet]
seed: 48
init_from: ${paths.root_dir}/src/normalstitch/pretrained/v3.ckpt
data:
  val_points_per_shape: 100000
  val_scored_points: 32
  val_source:
    names: [cow, homer]
model:
  net:
    qst_points: null        # v3's backbone: QST on all 256 points
    k: 20
    fit_head: jet
    fit_k: 64               # more than the backbone's graph (20): the head finds its own
    fit_iterations: 2       # the second fit's weights see the geometry relative to the first
    freeze_backbone: true
  loss:
    expert_weight: 0.0      # the frozen experts do not train
  optimizer:
    lr: 1.0e-3
  inference:                # what default.ckpt ships with (v3's settings)
    precision: auto
    qst_points: null
    overlap: 12
    refine:
      gate: jet
      threshold: 0.08
      gate_quantile: 0.25
stitch:
  refine:                   # today's refinement defaults (conf/stitch/default.yaml)
    gate: jet
    threshold: 0.08
trainer:
  max_epochs: 3
  max_time: "00:01:40:00"

# @package _global_
# The recipe of the shipped lean network, fast_net (src/normalstitch/pretrained/fast_net.ckpt,
# named fast.ckpt until 2026-12-25; this preset was `default_model_lean` until 2026-12-24, the
# name its provenance's command uses), key for key (tests/test_experiments.py checks it against
# fast_net.yaml's `config`): the first step of the shipped `fast` model, whose fit head
# (default_model.yaml with fast_fit's overrides) trains on this network frozen. The shipped v3 trained
# on with the lean options it runs with at inference, so that they cost no accuracy: the
# spatial transformer on a 64-point subsample of each 256-point patch (`qst_points`) and 16
# instead of 20 EdgeConv neighbours (`k`, also the QST's). Neither changes a parameter's
# shape, so v3's weights are the starting point. Seed 44: fresh clouds and patches. The
# monitor: two of the four monitor meshes (cow, homer) at the benchmark's 100,000 points in
# none / med / high.
#
#   python -m normalstitch.train +experiment=fast_model hydra.run.dir=outputs/fast_model
defaults: [v3_model, _self_]

task_name: fast_model
tags: [default_model, full, lean]
seed: 44
init_from: ${paths.root_dir}/src/normalstitch/pretrained/v3.ckpt
data:
  val_points_per_shape: 100000
  val_categories: [none, med, high]
  val_source:
    names: [cow, homer]
model:
  net:
    qst_points: 64
    k: 16
  inference:   # the checkpoint's inference default: the subsample it was trained with
    qst_points: 64
  optimizer:
    lr: 2.0e-4
stitch:
  refine:      # validated with today's refinement defaults (conf/stitch/default.yaml)
    gate: jet
    threshold: 0.08
trainer:
  max_epochs: 4

# @package _global_
# Default model, lean candidate (issues 13 and 15): the shipped v3 trained on with the lean
# options it will run with at inference, so that they cost no accuracy: the spatial
# transformer on a 64-point subsample of each 256-point patch (`qst_points`, about 1.6x on
# the network; applied to v3 without training it cost 0.86 degrees) and 16 instead of 20
# EdgeConv neighbours (`k`, also the QST's). Neither changes a parameter's shape, so v3's
# weights are the starting point. Seed 44: fresh clouds and patches (v2/v3 drew from 42,
# v4 from 43).
#
# The monitor is at the benchmark's density (the 5k-point monitor of v2-v4 did not predict
# the 100k figures: experiments/results/README.md, "Default model v4"): two of the four
# monitor meshes (cow, homer, never reported on) at 100,000 points in none / med / high.
#
#   python -m normalstitch.train +experiment=default_model_lean hydra.run.dir=outputs/default_model_lean
#
# Adopted only if its meshes/val average is within 0.3 degrees of v3 at the same overlap
# (the speed issue's rule) and, to replace v3 as the default, not worse (the default-model
# issue's rule).
defaults:
  - default_model_v3
  - _self_

task_name: default_model_lean
tags: [default_model, full, lean]
seed: 44
init_from: ${paths.root_dir}/src/normalstitch/pretrained/default.ckpt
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
trainer:
  max_epochs: 4
  max_time: "00:01:35:00"

# @package _global_
# The recipe of v3, the default model from 2026-12-16 to 2026-12-24 (this preset was
# `default_model` until then, the name the provenance files' commands use; now
# src/normalstitch/pretrained/v3.ckpt; the backbone of fast and of today's default):
# the full network (multi-branch + aggregation), K=256 with the paper's overlap 12, on
# PCPNet-sized clouds (100k points) of the 29 meshes of meshes/train and 9 analytic shapes in
# all six categories, the noisy ones drawn more often (a low-noise cloud 1.5x, medium/high 2x
# the patches of a clean one: 10,336 patches, 323 steps of 32 per epoch), monitored on four
# meshes of meshes/val (cow, homer, screwdriver, truck) at 5,000 points. About 90 minutes of
# 2 CPU cores (6 epochs, capped by trainer.max_time); on a GPU raise trainer.max_epochs and
# data.batch_size (scripts/device_train.sh).
#
#   python -m normalstitch.train +experiment=v3_model [init_from=CKPT] hydra.run.dir=outputs/v3_model
#
# v3 is the last stage of a chain (v1 from scratch, v2, v3: every stage's command, config and
# figures in pretrained/v3.yaml's `chain`); this file is that stage's config key for key
# (tests/test_experiments.py checks it against v3.yaml's `config`) except the task name
# and the starting weights: the stage continued from the v2 candidate, which left the tree
# (`git show 38f3f1a:experiments/results/default_model_v2/v2.ckpt > v2.ckpt`, then
# `init_from=v2.ckpt`). Without init_from it trains from scratch. init_from loads weights
# only; re-running the same command resumes from the run's last.ckpt instead.
defaults:
  - override /data: mixed
  - override /data/val_source: meshes   # the monitor: meshes/val clouds only
  - override /model/scheduler: cosine   # one cosine period over trainer.max_epochs
  - _self_

task_name: v3_model
tags: [default_model, full, v3]
data:
  points_per_shape: 100000
  eval_points: 5000
  patch_size: 256
  overlap: 12
  batch_size: 32
  val_batch_size: 128
  patches_per_shape: 32
  category_weights: {low: 1.5, med: 2.0, high: 2.0}
  val_shapes: [ellipsoid, box_union]   # unused by the meshes monitor; as in v3's config
  val_points_per_shape: 5000
  val_source:
    names: [cow, homer, screwdriver, truck]
model:
  net:
    variant: full
  optimizer:
    lr: 3.0e-4
# v3 was validated with the refinement's plane gate at 0.15 (the default then); the
# checkpoint ships the jet gate at 0.08 (pretrained/default.yaml `export`)
stitch:
  refine:
    gate: plane
    threshold: 0.15
trainer:
  max_epochs: 6
  # float32: bf16 autocast is slower than float32 on CPUs without AVX-512 BF16/AMX
  # (benchmarks/README.md); use bf16-mixed on CPUs that have them and on GPUs
  precision: 32
  log_every_n_steps: 20
  check_val_every_n_epoch: 1
  max_time: "00:01:35:00"
callbacks:
  model_checkpoint:
    every_n_epochs: 1

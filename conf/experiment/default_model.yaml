# @package _global_
# The model shipped in src/normalstitch/pretrained/default.ckpt (see its .yaml beside it
# for the exact command and config of the shipped file). Full network (multi-branch +
# aggregation), K=256 with the paper's overlap 12, on PCPNet-sized clouds (100k points) of
# the real training meshes plus analytic shapes, all six categories (data=mixed).
# Sized for a CPU budget of about 1.5 hours on 2 cores (10 epochs) (bf16 autocast: about 1.5 s per
# 32-patch step); on a GPU raise trainer.max_epochs and data.batch_size.
#
#   python -m normalstitch.train +experiment=default_model hydra.run.dir=outputs/default_model
#
# Re-running the same command resumes from outputs/default_model/checkpoints/last.ckpt.
defaults:
  - override /data: mixed
  - override /model/scheduler: cosine
  - _self_

task_name: default_model
tags: [default_model, full]
data:
  points_per_shape: 100000
  eval_points: 5000
  patch_size: 256
  overlap: 12
  batch_size: 32
  val_batch_size: 128
  patches_per_shape: 64        # 126 clouds x 64 = 8,064 patches (252 steps) per epoch
  # training shapes: data/mixed.yaml's. The shipped v1 was trained when meshes/train held
  # 10 meshes, with torus and box among its analytic shapes (exact config:
  # chain[0] of src/normalstitch/pretrained/default.yaml); meshes/train now has parts of
  # those names, and names must be unique.
  val_shapes: [ellipsoid, box_union]
  val_points_per_shape: 20000  # cheap monitor: 2 held-out shapes x 6 categories
model:
  net:
    variant: full
trainer:
  max_epochs: 10
  precision: bf16-mixed
  log_every_n_steps: 20
  check_val_every_n_epoch: 1
callbacks:
  model_checkpoint:
    every_n_epochs: 1

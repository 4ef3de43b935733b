# @package _global_
# Default model v2: the shipped model (v1, `+experiment=default_model`) trained further on
# all 29 meshes of meshes/train (10 figurines + 19 CAD-like parts) and the analytic shapes,
# in all six categories, with a monitor on real meshes: four meshes of meshes/val at 5,000
# points in the six categories (cheap enough for every epoch; the final figures come from
# `python -m normalstitch.evaluate data=meshes` on all 66 clouds at 100k points).
#
#   python -m normalstitch.train +experiment=default_model_v2 hydra.run.dir=outputs/default_model_v2
#
# Status (2026-12-16): trained 5 of 9 epochs (79 min, cores shared) -> the candidate
# experiments/results/default_model_v2/v2.ckpt: better than v1 on clean and density-varied
# meshes/val clouds, worse on medium/high noise, average 12.65 vs 12.53 on 24 clouds, so
# not shipped (experiments/results/README.md "Default model v2"); continued as
# +experiment=default_model_v3 (shipped). Continue with
# `init_from=experiments/results/default_model_v2/v2.ckpt` or from v1, noisy categories
# weighted up.
#
# init_from loads the weights only (optimiser and schedule start afresh); re-running the
# same command resumes from the run's last.ckpt instead. Sized for about 2 hours on 2 CPU
# cores without native bf16 (6 epochs, capped by trainer.max_time); on a GPU raise
# trainer.max_epochs and data.batch_size (scripts/device_train.sh).
defaults:
  - default_model
  - override /data/val_source: meshes   # the monitor: meshes/val clouds only
  - _self_

task_name: default_model_v2
tags: [default_model, full, v2]
init_from: ${paths.root_dir}/src/normalstitch/pretrained/default.ckpt
data:
  patches_per_shape: 32        # (29 meshes + 9 shapes) x 6 = 228 clouds x 32 = 7,296 patches
  val_points_per_shape: 5000
  val_source:
    names: [cow, homer, screwdriver, truck]
model:
  optimizer:
    lr: 3.0e-4
trainer:
  max_epochs: 6
  # float32: bf16 autocast is 1.3x *slower* than float32 on CPUs without AVX-512 BF16/AMX
  # (3.9 vs 5 s per 32-patch step here); use bf16-mixed on such CPUs and on GPUs
  precision: 32
  max_time: "00:01:55:00"      # ends inside one 3-hour session whatever the machine

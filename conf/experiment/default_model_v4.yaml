# @package _global_
# Default model v4 candidate: the shipped v3 (src/normalstitch/pretrained/default.ckpt)
# trained on with fresh data. v2 and v3 both ran with seed 42, so they drew their clouds
# (the point samples and noise of every training mesh) and much of their patches from the
# same generator; here seed 43 resamples all 228 training clouds (new points, new noise) and
# new patches, while the monitor (data.val_seed) stays the one v2/v3 were selected on, so
# its figures compare with v3's 24.34. Same data mix, noisy categories weighted up as in v3,
# a gentler restart of the cosine schedule (2e-4).
#
#   python -m normalstitch.train +experiment=default_model_v4 hydra.run.dir=outputs/default_model_v4
#
# Status (2026-12-17): run once, 3 epochs validated in 100 min with the cores shared
# (monitor 23.59, 23.50, 23.29 against v3's 24.34), stopped by hand when the 4th could not
# finish inside the cap; epoch 2 exported as experiments/results/default_model_v4/v4.ckpt.
# On 6 meshes/val clouds at 100k points it is 0.09 worse than v3 (13.20 vs 13.11): the
# 5k-point monitor does not predict the 100k figures; not shipped (experiments/results/README.md).
#
# Shipped only if its meshes/val average (66 clouds, `python -m normalstitch.evaluate
# data=meshes`) beats v3's 12.31 with the same inference settings.
defaults:
  - default_model_v3
  - _self_

task_name: default_model_v4
tags: [default_model, full, v4]
seed: 43
init_from: ${paths.root_dir}/src/normalstitch/pretrained/default.ckpt
model:
  optimizer:
    lr: 2.0e-4
trainer:
  max_epochs: 7
  max_time: "00:01:55:00"

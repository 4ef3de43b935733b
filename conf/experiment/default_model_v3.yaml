# @package _global_
# Default model v3 candidate: v2 (experiments/results/default_model_v2/v2.ckpt) trained on
# with the noisy categories drawn more often. v2 beat v1 on clean and density-varied
# meshes/val clouds but lost on medium/high noise; its training epochs held 19 new clean
# CAD parts and half v1's patches per cloud, so noisy patches were a smaller share. Here a
# low-noise cloud gets 1.5x and a medium/high-noise cloud 2x the patches of a clean one
# (med + high: 47 % of each epoch, v1 33 %).
#
#   python -m normalstitch.train +experiment=default_model_v3 hydra.run.dir=outputs/default_model_v3
#
# Status (2026-12-16): run once (6 epochs, 87 min, monitor 24.34) and shipped as
# src/normalstitch/pretrained/default.ckpt: 12.35 against v1's 12.53 on 24 meshes/val clouds
# with the same inference, 12.23 with the jet gate (experiments/results/README.md).
#
# Same data, monitor and float32 as v2 (conf/experiment/default_model_v2.yaml); a full
# cosine schedule over the epochs that fit about 90 minutes of 2 CPU cores (38 clouds x 6
# categories x 32 x 8.5 / 6 = 10,336 patches, 323 steps of 32 per epoch).
defaults:
  - default_model_v2
  - _self_

task_name: default_model_v3
tags: [default_model, full, v3]
init_from: ${paths.root_dir}/experiments/results/default_model_v2/v2.ckpt
data:
  category_weights: {low: 1.5, med: 2.0, high: 2.0}
trainer:
  max_epochs: 6
  max_time: "00:01:35:00"

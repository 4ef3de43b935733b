# @package _global_
# The paper's scale (GPU): PCPNet-sized clouds (100k points, 5,000 evaluated), the authors'
# patches per shape and batch sizes, a long schedule. The data config's own sizes are
# already the paper's; this file states the training length, and trains on the data that
# exists here (meshes/train + analytic shapes, data=mixed) unless the command names a data
# config: `scale=paper data=pcpnet data.pcpnet_root=DIR` trains on the PCPNet benchmark.
defaults:
  - override /data: mixed
trainer:
  max_epochs: 300
  check_val_every_n_epoch: 10

# @package _global_
# The paper's scale (GPU): PCPNet-sized clouds (100k points, 5,000 evaluated), the authors'
# patches per shape and batch sizes, a long schedule. The data config's own values are
# already the paper's; this file states the training length.
trainer:
  max_epochs: 300
  check_val_every_n_epoch: 10

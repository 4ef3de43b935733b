# @package _global_
# One batch of training and validation on CPU, no logger: checks the wiring in seconds.
trainer:
  fast_dev_run: true
  accelerator: cpu
  enable_model_summary: false

# DDP with two CPU processes over gloo: `trainer=ddp_cpu`. Exercises the distributed code
# path (samplers, metric reduction, rank-zero logging) on a machine without GPUs; it is
# not faster than one process on 2 cores.
defaults:
  - default

accelerator: cpu
devices: 2
strategy:
  _target_: lightning.pytorch.strategies.DDPStrategy
  process_group_backend: gloo
  # Lightning starts the other rank as a copy of this command line (no fork, no spawn
  # pickling), which is what Hydra apps need.
  start_method: popen
# SyncBatchNorm is CUDA-only in torch ("SyncBatchNorm layers only work with GPU modules").
sync_batchnorm: false

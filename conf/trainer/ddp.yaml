# All GPUs of one machine with Lightning's DistributedDataParallel: `trainer=ddp`.
# Lightning starts one process per device; the batch size is per process, so the
# effective batch is devices x data.batch_size (scale the learning rate if that matters).
# BatchNorm in the experts and the transform net sees per-process batches; sync_batchnorm
# makes its statistics those of the whole batch, as on one GPU.
defaults:
  - default

accelerator: gpu
devices: auto
strategy: ddp
sync_batchnorm: true
precision: 16-mixed

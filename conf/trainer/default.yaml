_target_: lightning.pytorch.Trainer
default_root_dir: ${paths.output_dir}
accelerator: auto
devices: 1
strategy: auto
num_nodes: 1
precision: 32-true
max_epochs: 10
max_steps: -1
limit_train_batches: null
limit_val_batches: null
check_val_every_n_epoch: 1
val_check_interval: null
log_every_n_steps: 10
gradient_clip_val: null
fast_dev_run: false
deterministic: false
enable_progress_bar: true
enable_model_summary: true
num_sanity_val_steps: 0
benchmark: false
# checkpoints written beside their target and renamed (Lightning's default moves a temp
# file from $TMPDIR, a non-atomic copy across filesystems): utils/checkpoint_io.py
plugins:
  - _target_: normalstitch.utils.checkpoint_io.AtomicCheckpointIO

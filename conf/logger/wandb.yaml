# Offline by default (these machines have no internet): runs land in ${paths.output_dir}/wandb
# and are uploaded later with `wandb sync <run dir>/wandb/offline-run-*`.
# `logger.wandb.offline=false` logs live where a network exists.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: normalstitch
  name: ${task_name}
  save_dir: ${paths.output_dir}
  offline: true
  log_model: false
  group: ${task_name}
  tags: ${tags}
  job_type: train

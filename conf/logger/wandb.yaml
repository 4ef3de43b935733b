# Offline by default (these machines have no internet): runs land in ${paths.output_dir}/wandb
# and are uploaded later with `wandb sync <run dir>/wandb/offline-run-*`.
# `logger.wandb.offline=false` logs live where a network exists. Pair with `callbacks=wandb`
# for the result tables and error renders.
wandb:
  _target_: lightning.pytorch.loggers.WandbLogger
  project: normalstitch
  # Hydra copies the launch-time `now` into every job of a multirun, so all jobs of one sweep
  # share this group (the sweep folder's name) and the dashboard compares them side by side.
  group: ${task_name}-${now:%Y-%m-%d_%H-%M-%S}
  name: ${task_name}-${hydra:job.override_dirname}
  save_dir: ${paths.output_dir}
  offline: true
  log_model: false
  tags: ${tags}
  job_type: train

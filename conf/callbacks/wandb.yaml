# The default callbacks plus W&B dashboards: `callbacks=wandb logger=wandb`.
# (The media callback is a no-op without a WandbLogger, so this list is safe with any logger.)
defaults:
  - default

wandb_media:
  _target_: normalstitch.callbacks.wandb_media.WandbMediaCallback
  every_n_epochs: 1
  max_points: 20000
  max_shapes: 6

# Default callbacks. Disable one with `callbacks.<name>=null`.
stitch_eval:
  _target_: normalstitch.callbacks.StitchEvalCallback
  sigma: ${stitch.sigma}          # conf/stitch/: the one home of the stitching settings
  strategy: ${stitch.strategy}
  refine: ${stitch.refine}
  log_per_shape: true
  baselines: []                   # e.g. [pca_medium, jet_small, jet_k18]: PCA/Jet on the same
                                  # clouds, named as evaluate.yaml's baselines

# Runs in on_validation_end, after stitch_eval has logged ${monitor} in on_validation_epoch_end.
model_checkpoint:
  _target_: normalstitch.callbacks.ModelCheckpoint   # Lightning's, with last.ckpt the newest
                                                   # state (callbacks/checkpoint.py)
  dirpath: ${paths.output_dir}/checkpoints
  monitor: ${monitor}
  mode: min
  save_last: true
  save_top_k: 1
  every_n_epochs: null  # null: after every validation; 1: also checkpoint each epoch (resume)
  filename: "epoch{epoch:03d}-rmse{val/rmse_avg:.2f}"
  auto_insert_metric_name: false
  # one last.ckpt, always the newest: with the counter on, a copied or moved run folder
  # resumed into last-v1.ckpt, last-v2.ckpt, ... and every later resume read the stale one
  enable_version_counter: false

progress_bar:
  _target_: lightning.pytorch.callbacks.TQDMProgressBar
  refresh_rate: 10

# Entry config of `python -m normalstitch.train`.
# `+experiment=NAME` appends a preset from conf/experiment/ (deliberately no `experiment`
# entry here: with one, `+experiment=` fails with "Multiple values for experiment").
defaults:
  - paths: default
  - data: synthetic
  - model: patch_net
  - stitch: default      # `stitch=paper`: the paper's select, no refinement
  - callbacks: default
  - trainer: default
  - logger: csv          # `logger=wandb` (offline by default), `logger=tensorboard`, `logger=[]`
  - hydra: default
  - scale: cpu           # `scale=paper` for the paper's sizes (GPU); `cpu` finishes in minutes on 2 cores
  - _self_
  - debug: null          # `debug=fast` -> fast_dev_run on CPU

task_name: train
tags: [dev]
seed: 42
# "last" resumes from <output_dir>/checkpoints/last.ckpt when it exists (re-run with the same
# hydra.run.dir to continue an interrupted run); a path resumes from that file; null never resumes.
ckpt_path: last
# weights to start a *new* run from (a full or slim checkpoint, e.g. the shipped
# src/normalstitch/pretrained/default.ckpt); ignored when the run resumes (ckpt_path)
init_from: null
# run the test loop (stitched evaluation on data.test_source) after fitting
test: false
# the metric returned to sweepers and used by the checkpoint callback
monitor: val/rmse_avg
# after training: PNG renders of the angle error of this many validation shapes (the worst
# first) in <run dir>/renders/, their paths printed; 0 for none
render_errors: 1

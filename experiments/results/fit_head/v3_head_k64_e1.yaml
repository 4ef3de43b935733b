name: the learned fit on v3 — a jet fit head over 64 patch neighbours on the frozen shipped v3 model (a candidate for the default, 2026-12-24; issue 30)
file: 'experiments/results/fit_head/v3_head_k64_e1.ckpt (shipped as src/normalstitch/pretrained/default.ckpt on 2026-12-24, the same weights: this copy left the tree then; `git show 26a7bed:experiments/results/fit_head/v3_head_k64_e1.ckpt` restores it)'
command: >-
  python -m normalstitch.train +experiment=default_model_next task_name=v3_head_k64
  init_from=/work/main/src/normalstitch/pretrained/v3.ckpt model.net.qst_points=null
  model.net.k=20 model.inference.qst_points=null model.inference.overlap=12
  trainer.max_epochs=3 trainer.max_time=00:01:40:00 hydra.run.dir=outputs/v3_head_k64
  (OMP_NUM_THREADS=1, NORMALSTITCH_SHARED_DATA=../shared/data). With the presets renamed the
  same day: +experiment=default_model and the same overrides (default_model is what
  default_model_next was)
export: python -m normalstitch.export outputs/v3_head_k64/checkpoints/epoch001-rmse11.02.ckpt experiments/results/fit_head/v3_head_k64_e1.ckpt --provenance v3_head_k64_e1.yaml
code_commit: 9620ec0 (the training code and presets; 7fd883e renamed the presets, no value changed)
init_from: 'src/normalstitch/pretrained/v3.ckpt (QST on all 256 points, k=20), frozen: only net.fit_head.* trained'
differs_from_the_default: 'v3 instead of fast as the frozen network (QST on all 256 points, k=20, inference r=12 instead of 8), 3 epochs instead of 5 (cosine over 3)'
trained:
  date: '2026-12-24'
  machine: '2-core x86_64 CPU (AMD EPYC, AVX2 only, so precision auto runs float32), torch 2.13.0+cpu, one thread; the other core ran inference probes and experiments/choose_refine.py'
  wall_minutes: 47
  epochs: 3 (all, cosine over 3)
  steps_per_epoch: 323
  batch_size: 32
  step_seconds: about 1.9-2.3 with the other core busy
  optimizer: Adam 1e-3, cosine over 3 epochs
  head: 'jet, fit_k 64, fit_iterations 2, tau 0.05, hidden 32, gate threshold 0.08 (18,658 parameters)'
  loss: 'the unoriented loss on the head normals and the network normals (expert term off: the experts are frozen)'
monitor: >-
  cow and homer of meshes/val at 100,000 points, 6 categories, 32 scored points per cloud (the
  same points as the default's run: seed 48), stitched at r=12 with the mean + jet-gated refinement
validation_history:
  epoch_val_rmse_avg: [11.507, 11.018, 11.021]
  the_default_run_same_monitor: [10.939, 10.960, 11.011, 10.846, 10.905]
selected:
  epoch: 1
  val_rmse_avg: 11.018
inference: 'v3''s own: mean + auto (jet gate 0.08), r=12, QST on all 256 points, precision auto; the head''s normals stitched (fit_head: true)'
evaluation:
  clouds: all 66 meshes/val clouds (shard=k/11 for k = 0..10), 100k points, seed 1042
  command: python -m normalstitch.evaluate ckpt=experiments/results/fit_head/v3_head_k64_e1.ckpt data=meshes variants=core renders=false baselines=null shard=k/11
  files: experiments/results/v3_head_k64_meshes_val/ (per_shape_shard*_11.csv, compare_default.md, compare_v3.md)
  mean+auto jet h0.08 (the shipped inference), 66 clouds:
    candidate: {none: 6.51, low: 9.77, med: 17.93, high: 25.58, gradient: 6.44, stripes: 6.19, average: 12.07}
    default (fast + head): {none: 6.50, low: 9.90, med: 18.20, high: 25.95, gradient: 6.43, stripes: 6.21, average: 12.20}
    v3: {none: 6.80, low: 10.13, med: 17.95, high: 25.62, gradient: 6.67, stripes: 6.70, average: 12.31}
  better_than_default_on: 46 of 66 clouds
  better_than_v3_on: 51 of 66 clouds
  select_average: {candidate: 13.02, default: 13.28}
  ms_per_point: 'evaluate''s timings on this CPU, the other core busy: median 1.65 (66 clouds) against the default''s 0.66 (8 clouds); not one benchmark run'
  verdict: 'better than the default on the 66 clouds (the issue''s rule for shipping); not shipped in the session that made it for want of time (the renames, the timing run)'

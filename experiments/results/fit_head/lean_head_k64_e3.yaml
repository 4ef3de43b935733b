name: lean learned fit, wide — a jet fit head over 64 patch neighbours on the frozen shipped fast model (shipped 2026-12-24 as the default model, pretrained/default.ckpt; issue 30)
file: "src/normalstitch/pretrained/default.ckpt (shipped as the default model; not duplicated here)"
command: >-
  python -m normalstitch.train +experiment=default_model_next
  'init_from=${paths.root_dir}/src/normalstitch/pretrained/fast.ckpt'
  model.net.qst_points=64 model.net.k=16 model.inference.qst_points=64
  model.inference.overlap=8 model.net.fit_k=64 seed=48 task_name=default_model_next_lean_k64
  trainer.max_epochs=5 trainer.max_time=00:01:25:00 hydra.run.dir=outputs/lean_head_k64
  (OMP_NUM_THREADS=1, NORMALSTITCH_SHARED_DATA=../shared/data)
export: python -m normalstitch.export outputs/lean_head_k64/checkpoints/epoch003-rmse10.85.ckpt src/normalstitch/pretrained/default.ckpt --provenance default.yaml
code_commit: 6a6bdd1 (the training code; the head's batch chunks of 9b644cd change no value)
init_from: 'src/normalstitch/pretrained/fast.ckpt (the lean v3: QST on 64 of 256 points, k=16), frozen: only net.fit_head.* trained'
differs_from_lean_head_e4: 'fit_k 64 instead of 16 (the head finds its own 64 nearest patch points; the backbone graph has 16), seed 48, 5 epochs'
trained:
  date: '2026-12-24'
  machine: 2-core x86_64 CPU (AMD EPYC, AVX-512 BF16), torch 2.13.0+cpu, one thread; the other core ran profiling, a helper's tests and, from epoch 2, an evaluation
  wall_minutes: 65
  epochs: 5 (all, cosine over 5)
  steps_per_epoch: 323
  batch_size: 32
  step_seconds: 'about 1.4 alone, up to 2.6 with the other core busy'
  optimizer: Adam 1e-3, cosine over 5 epochs
  head: 'jet, fit_k 64, fit_iterations 2, tau 0.05, hidden 32, gate threshold 0.08 (18,658 parameters)'
  loss: 'the unoriented loss on the head normals and the network normals (expert term off: the experts are frozen)'
monitor: >-
  cow and homer of meshes/val at 100,000 points, 6 categories, 32 scored points per cloud,
  stitched at the data default overlap r=12 (data.overlap) with the mean + jet-gated refinement
validation_history:
  epoch_val_rmse_avg: [10.939, 10.960, 11.011, 10.846, 10.905]
selected:
  epoch: 3
  val_rmse_avg: 10.846
inference: 'fast''s own: mean + auto (jet gate 0.08), r=8, QST on 64 points, precision auto; the head''s normals stitched (fit_head: true)'

name: lean learned fit — a jet fit head on the frozen shipped fast model (candidate, not shipped; issue 30)
file: lean_head_e4.ckpt
command: >-
  python -m normalstitch.train +experiment=default_model_next
  'init_from=${paths.root_dir}/src/normalstitch/pretrained/fast.ckpt'
  model.net.qst_points=64 model.net.k=16 model.inference.qst_points=64
  model.inference.overlap=8 seed=47 task_name=default_model_next_lean
  trainer.max_epochs=6 trainer.max_time=00:01:35:00 hydra.run.dir=outputs/lean_head
  (OMP_NUM_THREADS=1, NORMALSTITCH_SHARED_DATA=../shared/data)
export: python -m normalstitch.export outputs/lean_head/checkpoints/epoch004-rmse11.01.ckpt experiments/results/fit_head/lean_head_e4.ckpt
code_commit: fa3b9fc (training code; the run started from the tree of 2026-12-18 00:38)
init_from: 'src/normalstitch/pretrained/fast.ckpt (the lean v3: QST on 64 of 256 points, k=16), frozen: only net.fit_head.* trained'
trained:
  date: '2026-12-18'
  machine: 2-core x86_64 CPU (AMD EPYC, AVX2), torch 2.13.0+cpu, one thread; the other core ran tests and benchmarks
  wall_minutes: 61
  epochs: 6 (all, cosine over 6)
  steps_per_epoch: 323
  batch_size: 32
  step_seconds: 'about 0.9 (the frozen lean backbone under no_grad; v3 frozen: about 2)'
  optimizer: Adam 1e-3, cosine over 6 epochs
  head: 'jet, fit_k 16 (the first EdgeConv layer graph, k=16), fit_iterations 2, tau 0.05, hidden 32, gate threshold 0.08 (18,658 parameters)'
  loss: 'the unoriented loss on the head normals and the network normals (expert term off: the experts are frozen)'
monitor: >-
  cow and homer of meshes/val at 100,000 points, 6 categories, 32 scored points per cloud,
  stitched at the data default overlap r=12 (data.overlap) with the mean + jet-gated refinement
validation_history:
  epoch_val_rmse_avg: [11.259, 11.145, 11.144, 11.353, 11.011, 11.095]
selected:
  epoch: 4
  val_rmse_avg: 11.011
inference: 'fast''s own: mean + auto (jet gate 0.08), r=8, QST on 64 points, precision auto; the head''s normals stitched (fit_head: true)'

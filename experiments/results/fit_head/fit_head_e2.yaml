name: fit head on the frozen shipped v3 (candidate, not shipped; issue 30)
file: fit_head_e2.ckpt
command: python -m normalstitch.train +experiment=fit_head hydra.run.dir=outputs/fit_head
  (NORMALSTITCH_SHARED_DATA=../shared/data, OMP_NUM_THREADS=1, beside other work on a 2-core CPU)
export: python -m normalstitch.export outputs/fit_head/checkpoints/epoch002-rmse11.32.ckpt experiments/results/fit_head/fit_head_e2.ckpt
init_from: 'src/normalstitch/pretrained/default.ckpt (v3, frozen: only net.fit_head.* trained)'
trained:
  date: '2026-12-17'
  machine: 2-core x86_64 CPU (AVX2), torch 2.13.0+cpu, one thread; the other core ran tests
  epochs_completed: '4 of 8 (stopped by hand after epoch 3, to leave time for the held-out comparison)'
  selected: 'epoch 2 (best monitor)'
  steps_per_epoch: 323
  batch_size: 32
  optimizer: 'Adam 1e-3, cosine over 8 epochs (the rate was still high when stopped)'
  head: 'jet, fit_k 16, fit_iterations 2, tau 0.05, hidden 32, gate threshold 0.08 (18,658 parameters)'
monitor: cow and homer of meshes/val at 100,000 points, 6 categories, 32 scored points per cloud
validation_history:
  untrained_head: 11.562
  v3_without_head: 11.618
  epoch_val_rmse_avg: [11.582, 11.566, 11.324, 11.455]
held_out:
  clouds: 'the 7 meshes/val meshes outside the monitor (beast, decimated-knight, decimated-max, halftunnel, lion, nefertiti, spot) x 6 categories at 100,000 points, 32 scored points each'
  v3: 10.372
  fit_head_e2: 10.223
  paired_difference: '-0.149 +- 0.156 (bootstrap SE; stripes -1.163 +- 0.916, med +0.154 +- 0.097, all others within +-0.08)'
  verdict: not shipped (within noise; worse on med)

name: fit head on v3, then backbone and head fine-tuned together (run record; not shipped, checkpoint not kept; issue 30)
file: 'fit_head_ft_e2.ckpt (not kept: worse than v3 on the held-out clouds; the command below reproduces it)'
command: python -m normalstitch.train +experiment=fit_head task_name=fit_head_ft seed=47
  model.net.freeze_backbone=false model.loss.expert_weight=1.0 model.optimizer.lr=1e-4
  init_from=experiments/results/fit_head/fit_head_e2.ckpt trainer.max_epochs=4
  trainer.max_time=00:01:50:00 hydra.run.dir=/tmp/runs/fit_head_ft
  (code commit 38f3f1a; the preset fit_head is conf/experiment/default_model_next.yaml since;
  NORMALSTITCH_SHARED_DATA=../shared/data, OMP_NUM_THREADS=1, beside other work on a 2-core CPU)
export: python -m normalstitch.export /tmp/runs/fit_head_ft/checkpoints/epoch002-rmse10.23.ckpt
  experiments/results/fit_head/fit_head_ft_e2.ckpt --provenance fit_head_ft_e2.yaml
init_from: 'experiments/results/fit_head/fit_head_e2.ckpt (v3 + the frozen-backbone head, epoch 2): weights only'
trained:
  date: '2026-12-17'
  machine: 2-core x86_64 CPU (AMD EPYC, AVX2, no AVX-512 BF16), torch 2.13.0+cpu, one thread; the other core (and the first) ran refactoring tests, evaluations and helpers throughout
  epochs_completed: '4 of 4 (99 minutes)'
  selected: 'epoch 2 (best monitor, ModelCheckpoint)'
  steps_per_epoch: 323
  batch_size: 32
  optimizer: 'Adam 1e-4, cosine over 4 epochs (epoch 2 at 5e-5), all 1.05 M parameters'
  loss: 'unoriented loss on the head normals + the experts term (expert_weight 1.0)'
  train_loss_epoch_means_logged: [0.128, 0.132, 0.127, 0.168]
monitor: cow and homer of meshes/val at 100,000 points, 6 categories, 32 scored points per cloud
validation_history:
  v3_without_head: 11.618
  frozen_head_e2: 11.324
  epoch_val_rmse_avg: [10.592, 11.298, 10.234, 10.537]
  epoch_2_by_category: {none: 3.92, low: 8.64, med: 15.06, high: 21.51, gradient: 5.56, stripes: 6.71}
held_out:
  clouds: 'the 7 meshes/val meshes outside the monitor (beast, decimated-knight, decimated-max, halftunnel, lion, nefertiti, spot) x 6 categories at 100,000 points, 32 scored points each'
  command: python experiments/monitor_score.py CKPT --experiment default_model_next --threads 1 --json OUT 'data.val_source.names=[beast,decimated-knight,decimated-max,halftunnel,lion,nefertiti,spot]'
  v3: 10.372
  frozen_head_e2: 10.223
  epoch_0: '10.148 (-0.224 +- 0.163 against v3)'
  epoch_2: '10.442 (+0.070 +- 0.057 against v3): the monitor choice does not carry over'
  verdict: not shipped, not kept

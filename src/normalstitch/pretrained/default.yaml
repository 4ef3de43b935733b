name: normalstitch default model
file: default.ckpt
command: python -m normalstitch.train +experiment=default_model hydra.run.dir=outputs/default_model
export: python -m normalstitch.export outputs/default_model/checkpoints/epoch009-rmse9.70.ckpt
  src/normalstitch/pretrained/default.ckpt --set precision=auto --provenance default.yaml
code_commit: c2c5e5a (config and training code of the run)
trained:
  date: '2026-12-15'
  machine: 2-core x86_64 CPU (AVX-512 BF16/AMX), no GPU, torch 2.13.0+cpu
  wall_minutes: 67
  epochs: 10
  steps: 2520
  batch_size: 32
  patches_seen: 80640
  precision: bf16-mixed
  optimizer: Adam 1e-3, cosine to 1e-6
data:
  train: 'meshes/train (10 meshes) + 11 analytic shapes, each in 6 categories (clean,
    3 noise levels, 2 density variants): 126 clouds of 100,000 points'
  never_seen: meshes/val (evaluation only)
  checkpoint_selection: best val/rmse_avg on held-out analytic shapes ellipsoid +
    box_union (20,000 points, 6 categories)
validation_history:
  epoch_val_rmse_avg:
  - 16.12
  - 17.34
  - 13.38
  - 12.1
  - 11.99
  - 12.0
  - 10.71
  - 10.29
  - 10.14
  - 9.7
selected:
  epoch: 9
  val_rmse_avg: 9.7
config:
  paths:
    root_dir: <repository>
    shared_data_dir: <repository>/../shared/data
    cache_dir: <repository>/.cache
    log_dir: <repository>/outputs
    output_dir: <repository>/outputs/default_model
  data:
    _target_: normalstitch.data.datamodule.PatchDataModule
    points_per_shape: 100000
    eval_points: 5000
    patch_size: 256
    num_patches: null
    overlap: 12
    val_num_patches: null
    batch_size: 32
    val_batch_size: 128
    patches_per_shape: 64
    augment_rotation: false
    num_workers: 0
    seed: 42
    val_seed: 1042
    cache_dir: <repository>/.cache
    train_shapes:
    - sphere
    - cylinder
    - cone
    - torus
    - box
    - cube
    - icosahedron
    - star_sharp
    - sheet
    - plane
    - helix
    val_shapes:
    - ellipsoid
    - box_union
    train_categories:
    - none
    - low
    - med
    - high
    - gradient
    - stripes
    val_categories:
    - none
    - low
    - med
    - high
    - gradient
    - stripes
    val_points_per_shape: 20000
    train_source:
      _target_: normalstitch.data.sources.CombinedSource
      sources:
      - _target_: normalstitch.data.sources.MeshSource
        root: <repository>/../shared/data/meshes/train
        split: train
        num_points: 100000
        categories:
        - none
        - low
        - med
        - high
        - gradient
        - stripes
        eval_points: 5000
        seed: 42
        cache_dir: <repository>/.cache
      - _target_: normalstitch.data.sources.SyntheticSource
        shapes:
        - sphere
        - cylinder
        - cone
        - torus
        - box
        - cube
        - icosahedron
        - star_sharp
        - sheet
        - plane
        - helix
        num_points: 100000
        categories:
        - none
        - low
        - med
        - high
        - gradient
        - stripes
        eval_points: 5000
        seed: 42
        cache_dir: <repository>/.cache
    val_source:
      _target_: normalstitch.data.sources.SyntheticSource
      shapes:
      - ellipsoid
      - box_union
      num_points: 20000
      categories:
      - none
      - low
      - med
      - high
      - gradient
      - stripes
      eval_points: 5000
      seed: 1042
      cache_dir: <repository>/.cache
    test_source: null
  model:
    optimizer:
      _target_: torch.optim.Adam
      _partial_: true
      lr: 0.001
      weight_decay: 0.0
    scheduler:
      _target_: torch.optim.lr_scheduler.CosineAnnealingLR
      _partial_: true
      T_max: 10
      eta_min: 1.0e-06
    _target_: normalstitch.models.module.NormalStitchModule
    _recursive_: false
    scheduler_interval: epoch
    net:
      _target_: normalstitch.models.patch_net.PatchNet
      variant: full
      num_experts: null
      use_qst: true
      use_attention: null
      k: 20
      dilations:
      - 1
      - 1
      - 4
      - 4
      edge_channels: 64
      num_concat: 3
      head_widths:
      - 64
      - 32
      dropout: 0.3
      qst_k: null
      qst_points: null
      qst_edge_widths:
      - 64
      - 128
      qst_point_width: 1024
      qst_fc_widths:
      - 512
      - 256
      num_heads: 8
      attention_scale: learnable
      feedforward_dim: 0
      residual_norm: true
      attention_dropout: 0.0
      validate_input: true
    loss:
      _target_: normalstitch.models.loss.PatchNormalLoss
      squared: true
      normalize: true
      spatial_weight: true
      spatial_temperature: 0.8
    inference:
      patch_size: 256
      overlap: 12
      sigma: 0.5
      strategy: select
  callbacks:
    stitch_eval:
      _target_: normalstitch.callbacks.StitchEvalCallback
      sigma: 0.5
      strategy: select
      log_per_shape: true
    model_checkpoint:
      _target_: lightning.pytorch.callbacks.ModelCheckpoint
      dirpath: <repository>/outputs/default_model/checkpoints
      monitor: val/rmse_avg
      mode: min
      save_last: true
      save_top_k: 1
      every_n_epochs: 1
      filename: epoch{epoch:03d}-rmse{val/rmse_avg:.2f}
      auto_insert_metric_name: false
    progress_bar:
      _target_: lightning.pytorch.callbacks.TQDMProgressBar
      refresh_rate: 10
  trainer:
    _target_: lightning.pytorch.Trainer
    default_root_dir: <repository>/outputs/default_model
    accelerator: auto
    devices: 1
    strategy: auto
    num_nodes: 1
    precision: bf16-mixed
    max_epochs: 10
    max_steps: -1
    limit_train_batches: null
    limit_val_batches: null
    check_val_every_n_epoch: 1
    val_check_interval: null
    log_every_n_steps: 20
    gradient_clip_val: null
    fast_dev_run: false
    deterministic: false
    enable_progress_bar: true
    enable_model_summary: true
    num_sanity_val_steps: 0
    benchmark: false
  logger:
    csv:
      _target_: lightning.pytorch.loggers.CSVLogger
      save_dir: <repository>/outputs/default_model
      name: csv
      version: ''
  task_name: default_model
  tags:
  - default_model
  - full
  seed: 42
  ckpt_path: last
  test: false
  monitor: val/rmse_avg
inference_defaults:
  patch_size: 256
  overlap: 12
  sigma: 0.5
  strategy: mean
  refine:
    mode: auto
    neighbours: 16
    tau: 0.05
    threshold: 0.15
    order: 2
    iterations: 1
    chunk_size: 65536
  re_export: python -m normalstitch.export src/normalstitch/pretrained/default.ckpt
    src/normalstitch/pretrained/default.ckpt --set strategy=mean --set refine.mode=auto
    --set refine.tau=0.05 --set refine.threshold=0.15 --set refine.order=2
    --set refine.neighbours=16 --set refine.iterations=1   (2026-12-16; weights unchanged)
  why_strategy_and_refine: chosen on 18 meshes/train CAD-part clouds the model never trained
    on (experiments/choose_refine.py) - select 24.48, mean 23.61, mean + auto jet (tau 0.05,
    threshold 0.15) 22.63 average RMSE, no category more than 0.1 degrees worse than mean;
    the paper's select stays available (strategy=select refine=none, stitch=paper)
  precision: auto
  why_precision_auto: bf16 autocast changed the average RMSE by +0.007 degrees and
    ran 1.41x faster (benchmarks/inference_options.py on 24 held-out analytic clouds);
    qst_points=64 cost +0.86 degrees and was rejected
evaluation:
  meshes_val_inference_defaults:
    date: '2026-12-16'
    command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false
      (two processes, merged by experiments/inference_accuracy_tables.py)
    clouds: 30 (beast, cow, decimated-knight, decimated-max, halftunnel x 6 categories); 48
      scored in all (None/Med/Gradient of all 11 meshes)
    rmse_avg_complete: {select: 15.02, mean: 14.15, mean_auto_default: 13.06, pca_medium: 16.57,
      jet_small: 24.24}
    rmse_default:
      none: 7.52
      low: 11.26
      med: 18.36
      high: 26.24
      gradient: 7.53
      stripes: 7.42
    results: experiments/results/inference_accuracy/
  meshes_val:
    command: python -m normalstitch.evaluate data=meshes
    rmse_avg: 14.43
    rmse:
      none: 9.68
      low: 11.0
      med: 19.02
      high: 27.64
      gradient: 9.38
      stripes: 9.88
    best_single_scale_baseline:
      name: pca_medium
      rmse_avg: 16.17
    ms_per_point: 0.256
    results: experiments/results/meshes_val/
  pcpnet_armadillo100k:
    command: python -m normalstitch.evaluate data=pcpnet data.list_file=trainingset_no_noise.txt
      data.skip_missing=true
    rmse: 15.22
    pca_small: 9.5
    jet_small: 8.68
    note: armadillo is a training mesh; not a held-out figure

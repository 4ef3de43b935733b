name: 'normalstitch fast_net model (lean v3: QST on 64 of 256 points, k=16, overlap 8, the
  network alone; shipped 2026-12-17 as pretrained/fast.ckpt, named fast_net.ckpt since
  2026-12-25, the same file: the name fast went to the lean model with the cloud fit head;
  its BatchNorm statistics recomputed on 2026-12-25: batchnorm_recalibration below)'
file: fast_net.ckpt (fast.ckpt until 2026-12-25; the commands below name the file of their day)
command: python -m normalstitch.train +experiment=default_model_lean hydra.run.dir=outputs/default_model_lean
  (run from a copy of the tree at the code commit, NORMALSTITCH_SHARED_DATA=../shared/data)
export: python -m normalstitch.export outputs/default_model_lean/checkpoints/epoch001-rmse17.20.ckpt
  src/normalstitch/pretrained/fast.ckpt --set precision=auto --set overlap=8 --provenance
  fast.yaml
code_commit: 1c7cc12 (training code) + conf/experiment/default_model_lean.yaml (committed
  as 188a635)
init_from: 'v3: src/normalstitch/pretrained/default.ckpt at the time, pretrained/v3.ckpt since
  2026-12-24 (weights only; its provenance under chain[-1])'
trained:
  date: '2026-12-17'
  machine: 2-core x86_64 CPU without AVX-512 BF16/AMX, no GPU, torch 2.13.0+cpu; for
    the first 40 minutes the cores were shared with one inference job (experiments/choose_overlap.py)
  wall_minutes: 52.5
  epochs: 2
  steps: 646
  batch_size: 32
  patches_seen: 20672
  precision: '32 (float32: bf16 is emulated, slower, on this CPU)'
  optimizer: Adam 2e-4, cosine schedule over 4 epochs
  seed: '44 (v2/v3: 42, v4: 43): every training cloud resampled, new patches'
  lean_options: model.net.qst_points=64 (random 64 of 256 in training, strided at
    inference), model.net.k=16 (EdgeConv and QST neighbours); parameter shapes unchanged
    (1.03 M)
cumulative:
  wall_minutes: 285.5
  patches_seen: 199808
  steps: 6244
  runs:
  - v1 default_model (2026-12-15)
  - v2 default_model_v2 (2026-12-16)
  - v3 default_model_v3 (2026-12-16)
  - lean default_model_lean (2026-12-17)
checkpoint_selection: 'best val/rmse_avg on cow and homer (meshes/val) at 100,000
  points in none/med/high (the shipped inference: mean + jet-gated refinement, r=12);
  those 2 meshes are left out of the comparison below. v3 on the same 6 clouds (experiments/results/meshes_val_v3):
  17.22'
validation_history:
  epoch_val_rmse_avg:
  - 17.26
  - 17.2
  - 17.25
  v3_on_the_same_monitor: 17.22
selected:
  epoch: 1
  val_rmse_avg: 17.2
inference:
  overlap: 8.0
  qst_points: 64
  precision: auto
  overlap_choice: 'the lowest r of 6 and 8 whose average on the 6 clouds below stays
    within 0.3 degrees of v3 at r=12 (the speed issue''s budget): r=6 +0.34 (out),
    r=8 +0.22. On 8 meshes/train clouds with v3 (experiments/choose_overlap.py): r=8
    +0.10, r=6 +0.20, r=4 +0.35 against r=12'
  training_run: stopped by hand during epoch 3 to leave time for the evaluation; epoch
    2's monitor 17.25
evaluation:
  clouds: 'nefertiti, spot x none, med, high (meshes/val, 100k points, PCPNet protocol,
    seed 1042: the clouds of experiments/results/meshes_val_v3 and of the v4 comparison)'
  command: python -m normalstitch.evaluate data=meshes variants=core renders=false
    baselines=null ckpt=fast '+data.val_source.names=[nefertiti,spot]' 'data.val_categories=[none,med,high]'
    overlap=R
  results:
    mean+auto jet h0.08:
      v3 r=12 (default):
        none: 6.33
        med: 13.62
        high: 19.39
        average: 13.11
      fast r=8 (shipped fast):
        none: 6.25
        med: 13.93
        high: 19.81
        average: 13.33
      fast r=6:
        none: 6.26
        med: 14.03
        high: 20.05
        average: 13.45
      fast r=12:
        none: 6.24
        med: 13.86
        high: 19.67
        average: 13.25
      v3 r=6:
        none: 6.24
        med: 13.71
        high: 19.72
        average: 13.22
    select:
      v3 r=12 (default):
        none: 8.18
        med: 14.26
        high: 20.92
        average: 14.45
      fast r=8 (shipped fast):
        none: 8.09
        med: 14.89
        high: 21.67
        average: 14.89
      fast r=6:
        none: 8.11
        med: 15.14
        high: 21.9
        average: 15.05
      fast r=12:
        none: 8.14
        med: 14.73
        high: 21.51
        average: 14.79
      v3 r=6:
        none: 8.27
        med: 14.61
        high: 21.34
        average: 14.74
batchnorm_recalibration:
  date: '2026-12-25'
  what: 'the BatchNorm running statistics (13 layers: QST, backbone, experts) recomputed with
    the final weights as a plain average over 4,096 training patches, dropout off; no weight
    changed (docs/model.md, "BatchNorm statistics, recomputed"). The file before it:
    git show 8219ad8:src/normalstitch/pretrained/fast_net.ckpt'
  export: 'python -m normalstitch.export fast_net fast_net.ckpt --recalibrate-bn 4096 (--recipe
    v3_model, --recalibrate-seed 7, batches of 64: the defaults), one thread'
  code_commit: the commit that adds normalstitch.models.batchnorm (the same change as this file)
  choice: 'dropout off against on, on 12 meshes/train clouds (fertility, angle-block x 6
    categories; experiments/dump_stitched.py --split train, then eval_cloud_fit.py), mean +
    auto jet h0.08: before 11.79, dropout on 11.70, dropout off 11.69'
  evaluation_meshes_val_66:
    method: 'experiments/dump_stitched.py --split val --ckpt <the file> --features --shard i/2,
      then experiments/eval_cloud_fit.py --init fast_fit (the network''s rows: mean + the
      shipped refinement recomputed from the dump); the same clouds as evaluation_meshes_val_66
      below'
    mean+auto jet h0.08:
      before: {none: 6.82, low: 10.27, med: 18.22, high: 25.94, gradient: 6.70, stripes: 6.70, average: 12.44}
      recalibrated: {none: 6.77, low: 10.15, med: 18.16, high: 25.90, gradient: 6.66, stripes: 6.61, average: 12.37}
    files: experiments/results/bn_recalibration/
evaluation_meshes_val_66:
  date: '2026-12-17'
  clouds: all 66 clouds of meshes/val (11 meshes x 6 categories, 100k points, seed 1042), the
    clouds of experiments/results/meshes_val_v3
  command: python -m normalstitch.evaluate data=meshes variants=core renders=false baselines=null
    ckpt=fast shard=i/2 (i = 0, 1), merged; experiments/results/fast_meshes_val/
  mean+auto jet h0.08 (the shipped inference):
    fast: {none: 6.81, low: 10.27, med: 18.22, high: 25.94, gradient: 6.70, stripes: 6.71, average: 12.44}
    v3: {none: 6.80, low: 10.13, med: 17.95, high: 25.62, gradient: 6.67, stripes: 6.70, average: 12.31}
  select:
    fast: {average: 14.44}
    v3: {average: 14.05}
wide_fit:
  date: '2026-12-25'
  what: 'the refinement block gains the wide fit on noisy regions (refine.wide_neighbours 256,
    wide_frame_neighbours 32, wide_tau 0.3, wide_threshold 0.25; docs/stitching.md, "The wide
    fit on noisy regions"); no weight changed (bit-identical). The file before it: git show
    2230a87:src/normalstitch/pretrained/fast_net.ckpt'
  export: python -m normalstitch.export src/normalstitch/pretrained/fast_net.ckpt OUT --set refine.wide_neighbours=256
  choice: 'on 24 meshes/train clouds (v3''s stitch of angle-block, armadillo, cycloidal, fertility x
    6 categories), experiments/choose_wide_fit.py: 18.216 -> 18.144 (Med -0.20, High -0.23)'
  evaluation_meshes_val_66:
    method: 'the dumps of batchnorm_recalibration.evaluation_meshes_val_66, then experiments/eval_cloud_fit.py --init fast_fit --wide 256 (the network''s rows)'
    mean+auto jet h0.08: {none: 6.77, low: 10.15, med: 18.16, high: 25.90, gradient: 6.66, stripes: 6.61, average: 12.37}
    mean+auto jet h0.08 + wide fit: {none: 6.77, low: 10.24, med: 17.55, high: 25.20, gradient: 6.66, stripes: 6.61, average: 12.17}
    files: experiments/results/wide_fit/ (experiments/results/README.md, "The wide fit on noisy regions")
config:
  paths:
    root_dir: ${ns_root:}
    shared_data_dir: ${oc.env:NORMALSTITCH_SHARED_DATA,${paths.root_dir}/../shared/data}
    cache_dir: ${oc.env:NORMALSTITCH_CACHE,${paths.root_dir}/.cache}
    log_dir: ${paths.root_dir}/outputs
    output_dir: ${hydra:runtime.output_dir}
  data:
    _target_: normalstitch.data.datamodule.PatchDataModule
    points_per_shape: 100000
    eval_points: 5000
    patch_size: 256
    num_patches: null
    overlap: 12
    patch_mode: euclidean
    val_num_patches: null
    batch_size: 32
    val_batch_size: 128
    patches_per_shape: 32
    category_weights:
      low: 1.5
      med: 2.0
      high: 2.0
    augment_rotation: false
    num_workers: 0
    seed: ${seed}
    val_seed: 1042
    cache_dir: ${paths.cache_dir}
    train_shapes:
    - sphere
    - cylinder
    - cone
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
    - med
    - high
    val_points_per_shape: 100000
    meshes_root: ${paths.shared_data_dir}/meshes
    pcpnet_root: ${paths.shared_data_dir}/pcpnet
    train_list: trainingset_whitenoise.txt
    val_list: validationset_whitenoise.txt
    test_list: testset_all.txt
    skip_missing: false
    test_source: null
    train_source:
      sources:
        meshes:
          _target_: normalstitch.data.sources.MeshSource
          root: ${data.meshes_root}/train
          num_points: ${data.points_per_shape}
          categories: ${data.train_categories}
          eval_points: ${data.eval_points}
          seed: ${data.seed}
          cache_dir: ${data.cache_dir}
        analytic:
          _target_: normalstitch.data.sources.SyntheticSource
          shapes: ${data.train_shapes}
          num_points: ${data.points_per_shape}
          categories: ${data.train_categories}
          eval_points: ${data.eval_points}
          seed: ${data.seed}
          cache_dir: ${data.cache_dir}
      _target_: normalstitch.data.sources.CombinedSource
    val_source:
      _target_: normalstitch.data.sources.MeshSource
      root: ${data.meshes_root}/val
      num_points: ${data.val_points_per_shape}
      categories: ${data.val_categories}
      eval_points: ${data.eval_points}
      seed: ${data.val_seed}
      cache_dir: ${data.cache_dir}
      names:
      - cow
      - homer
  model:
    optimizer:
      _target_: torch.optim.Adam
      _partial_: true
      lr: 0.0002
      weight_decay: 0.0
    scheduler:
      _target_: torch.optim.lr_scheduler.CosineAnnealingLR
      _partial_: true
      T_max: ${trainer.max_epochs}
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
      k: 16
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
      qst_points: 64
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
      patch_size: ${data.patch_size}
      overlap: ${data.overlap}
      patch_mode: ${data.patch_mode}
      sigma: ${stitch.sigma}
      strategy: ${stitch.strategy}
      refine: ${stitch.refine}
      qst_points: 64
      precision: '32'
  stitch:
    sigma: 0.5
    strategy: mean
    refine:
      mode: auto
      neighbours: 16
      tau: 0.05
      threshold: 0.08
      order: 2
      gate: jet
      gate_quantile: 0.25
      iterations: 1
      chunk_size: 65536
  callbacks:
    stitch_eval:
      _target_: normalstitch.callbacks.StitchEvalCallback
      sigma: ${stitch.sigma}
      strategy: ${stitch.strategy}
      refine: ${stitch.refine}
      log_per_shape: true
      baselines: []
    model_checkpoint:
      _target_: lightning.pytorch.callbacks.ModelCheckpoint
      dirpath: ${paths.output_dir}/checkpoints
      monitor: ${monitor}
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
    default_root_dir: ${paths.output_dir}
    accelerator: auto
    devices: 1
    strategy: auto
    num_nodes: 1
    precision: 32
    max_epochs: 4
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
    plugins:
    - _target_: normalstitch.utils.checkpoint_io.AtomicCheckpointIO
    max_time: 00:01:35:00
  logger:
    csv:
      _target_: normalstitch.utils.loggers.ResumableCSVLogger
      save_dir: ${paths.output_dir}
      name: csv
      version: ''
  task_name: default_model_lean
  tags:
  - default_model
  - full
  - lean
  seed: 44
  ckpt_path: last
  init_from: ${paths.root_dir}/src/normalstitch/pretrained/default.ckpt
  test: false
  monitor: val/rmse_avg
chain:
- name: normalstitch default model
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
    checkpoint_selection: best val/rmse_avg on held-out analytic shapes ellipsoid
      + box_union (20,000 points, 6 categories)
  selected:
    epoch: 9
    val_rmse_avg: 9.7
  evaluation:
    meshes_val_inference_defaults:
      date: '2026-12-16'
      command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false
        (two processes, merged by experiments/inference_accuracy_tables.py)
      clouds: 30 (beast, cow, decimated-knight, decimated-max, halftunnel x 6 categories);
        48 scored in all (None/Med/Gradient of all 11 meshes)
      rmse_avg_complete:
        select: 15.02
        mean: 14.15
        mean_auto_default: 13.06
        pca_medium: 16.57
        jet_small: 24.24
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
- name: normalstitch default model v2 candidate (not shipped)
  file: v2.ckpt
  command: 'python -m normalstitch.train +experiment=default_model_v2 trainer.max_epochs=9
    ''trainer.max_time="00:01:35:00"'' hydra.run.dir=outputs/default_model_v2 (stopped
    by hand after the epoch-4 validation: epoch 5 could not finish and validate inside
    max_time)'
  export: python -m normalstitch.export outputs/default_model_v2/checkpoints/epoch004-rmse24.16.ckpt
    experiments/results/default_model_v2/v2.ckpt --provenance v2.yaml
  code_commit: 1394d87 (config and training code of the run)
  init_from: 'v1: src/normalstitch/pretrained/default.ckpt of 2026-12-15 (weights
    only; its provenance under chain[0])'
  trained:
    date: '2026-12-16'
    machine: 2-core x86_64 CPU without AVX-512 BF16/AMX, no GPU, torch 2.13.0+cpu;
      the cores were shared with other work for most of the run
    wall_minutes: 79
    epochs: 5
    steps: 1140
    batch_size: 32
    patches_seen: 36480
    precision: '32 (float32: bf16 is emulated, slower, on this CPU)'
    optimizer: Adam 3e-4, cosine schedule over 9 epochs, stopped after 5
  cumulative:
    wall_minutes: 146
    patches_seen: 117120
    steps: 3660
    runs:
    - v1 default_model (2026-12-15)
    - v2 default_model_v2 (2026-12-16)
  data:
    train: 'meshes/train (29 meshes: 10 figurines + 19 CAD-like parts) + 9 analytic
      shapes, each in 6 categories: 228 clouds of 100,000 points, 32 patches per cloud
      per epoch'
    never_seen_in_training: meshes/val
    checkpoint_selection: best val/rmse_avg on 4 meshes of meshes/val (cow, homer,
      screwdriver, truck) at 5,000 points, 6 categories; those 4 meshes are therefore
      left out of the comparison below
  validation_history:
    epoch_val_rmse_avg:
    - 25.12
    - 24.38
    - 24.68
    - 24.68
    - 24.16
    v1_on_the_same_monitor: 25.34
    command_v1: python experiments/monitor_score.py src/normalstitch/pretrained/default.ckpt
  selected:
    epoch: 4
    val_rmse_avg: 24.16
  inference_defaults:
    patch_size: 256
    overlap: 12.0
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
    qst_points: null
    precision: '32'
  evaluation:
    meshes_val:
      date: '2026-12-16'
      command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false
        baselines=null ckpt=v2.ckpt '+data.val_source.names=[beast,decimated-knight,decimated-max,halftunnel]'
        shard=i/2 (i = 0, 1; two processes)
      compared_with: v1's per_shape.csv of 2026-12-16 (experiments/results/inference_accuracy/all),
        same code path (v1 re-run on beast/none today reproduced it bit for bit)
      clouds: 24 (beast, decimated-knight, decimated-max, halftunnel x 6 categories;
        the monitor's meshes left out)
      rmse_avg:
        v1_default: 12.53
        v2_default: 12.65
        v1_select: 14.46
        v2_select: 14.76
      rmse_default_v2:
        none: 6.69
        low: 10.5
        med: 18.18
        high: 27.02
        gradient: 6.79
        stripes: 6.74
      rmse_default_v1:
        none: 7.1
        low: 10.81
        med: 17.49
        high: 25.63
        gradient: 7.14
        stripes: 6.98
      verdict: not shipped (average 0.13 higher than v1; better on clean and density-varied
        clouds, worse on medium and high noise)
- name: normalstitch default model (v3, shipped 2026-12-16)
  file: default.ckpt
  command: python -m normalstitch.train +experiment=default_model_v3 hydra.run.dir=outputs/default_model_v3
    (run from a copy of the tree at the code commit, NORMALSTITCH_SHARED_DATA=../shared/data)
  export: python -m normalstitch.export outputs/default_model_v3/checkpoints/epoch005-rmse24.34.ckpt
    src/normalstitch/pretrained/default.ckpt --set precision=auto --set refine.gate=jet
    --set refine.threshold=0.08 --set refine.gate_quantile=0.25 --provenance default.yaml
  code_commit: 82fea7c (config and training code of the run)
  init_from: 'v2: experiments/results/default_model_v2/v2.ckpt (weights only; its
    provenance under chain[-1])'
  trained:
    date: '2026-12-16'
    machine: 2-core x86_64 CPU without AVX-512 BF16/AMX, no GPU, torch 2.13.0+cpu;
      cores shared with light work (refactoring, small tests, one niced inference
      job) for most of the run
    wall_minutes: 87
    epochs: 6
    steps: 1938
    batch_size: 32
    patches_seen: 62016
    precision: '32 (float32: bf16 is emulated, slower, on this CPU)'
    optimizer: Adam 3e-4, cosine schedule over the 6 epochs (completed)
  cumulative:
    wall_minutes: 233
    patches_seen: 179136
    steps: 5598
    runs:
    - v1 default_model (2026-12-15)
    - v2 default_model_v2 (2026-12-16)
    - v3 default_model_v3 (2026-12-16)
  data:
    train: 'meshes/train (29 meshes) + 9 analytic shapes, each in 6 categories: 228
      clouds of 100,000 points; 32 patches per cloud per epoch, x1.5 for low noise
      and x2 for medium/high noise (data.category_weights): 10,336 patches (323 steps)
      per epoch'
    never_seen_in_training: meshes/val
    checkpoint_selection: best val/rmse_avg on 4 meshes of meshes/val (cow, homer,
      screwdriver, truck) at 5,000 points, 6 categories; those 4 meshes are therefore
      left out of the comparison below
  validation_history:
    epoch_val_rmse_avg:
    - 25.13
    - 24.96
    - 24.62
    - 24.6
    - 24.4
    - 24.34
    v2_on_the_same_monitor: 24.16
    v1_on_the_same_monitor: 25.34
  selected:
    epoch: 5
    val_rmse_avg: 24.34
  config:
    paths:
      root_dir: ${ns_root:}
      shared_data_dir: ${oc.env:NORMALSTITCH_SHARED_DATA,${paths.root_dir}/../shared/data}
      cache_dir: ${oc.env:NORMALSTITCH_CACHE,${paths.root_dir}/.cache}
      log_dir: ${paths.root_dir}/outputs
      output_dir: ${hydra:runtime.output_dir}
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
      patches_per_shape: 32
      category_weights:
        low: 1.5
        med: 2.0
        high: 2.0
      augment_rotation: false
      num_workers: 0
      seed: ${seed}
      val_seed: 1042
      cache_dir: ${paths.cache_dir}
      train_shapes:
      - sphere
      - cylinder
      - cone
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
      val_points_per_shape: 5000
      train_source:
        _target_: normalstitch.data.sources.CombinedSource
        sources:
        - _target_: normalstitch.data.sources.MeshSource
          root: ${paths.shared_data_dir}/meshes/train
          split: train
          num_points: ${data.points_per_shape}
          categories: ${data.train_categories}
          eval_points: ${data.eval_points}
          seed: ${data.seed}
          cache_dir: ${data.cache_dir}
        - _target_: normalstitch.data.sources.SyntheticSource
          shapes: ${data.train_shapes}
          num_points: ${data.points_per_shape}
          categories: ${data.train_categories}
          eval_points: ${data.eval_points}
          seed: ${data.seed}
          cache_dir: ${data.cache_dir}
      val_sources:
        analytic: null
        meshes:
          _target_: normalstitch.data.sources.MeshSource
          root: ${paths.shared_data_dir}/meshes/val
          names:
          - cow
          - homer
          - screwdriver
          - truck
          num_points: ${data.val_points_per_shape}
          categories: ${data.val_categories}
          eval_points: ${data.eval_points}
          seed: ${data.val_seed}
          cache_dir: ${data.cache_dir}
      val_source:
        _target_: normalstitch.data.sources.CombinedSource
        sources: ${oc.dict.values:data.val_sources}
      test_source: null
    model:
      optimizer:
        _target_: torch.optim.Adam
        _partial_: true
        lr: 0.0003
        weight_decay: 0.0
      scheduler:
        _target_: torch.optim.lr_scheduler.CosineAnnealingLR
        _partial_: true
        T_max: ${trainer.max_epochs}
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
        patch_size: ${data.patch_size}
        overlap: ${data.overlap}
        sigma: ${stitch.sigma}
        strategy: ${stitch.strategy}
        refine: ${stitch.refine}
        qst_points: null
        precision: '32'
    stitch:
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
    callbacks:
      stitch_eval:
        _target_: normalstitch.callbacks.StitchEvalCallback
        sigma: ${stitch.sigma}
        strategy: ${stitch.strategy}
        refine: ${stitch.refine}
        log_per_shape: true
      model_checkpoint:
        _target_: lightning.pytorch.callbacks.ModelCheckpoint
        dirpath: ${paths.output_dir}/checkpoints
        monitor: ${monitor}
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
      default_root_dir: ${paths.output_dir}
      accelerator: auto
      devices: 1
      strategy: auto
      num_nodes: 1
      precision: 32
      max_epochs: 6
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
      plugins:
      - _target_: normalstitch.utils.checkpoint_io.AtomicCheckpointIO
      max_time: 00:01:35:00
    logger:
      csv:
        _target_: normalstitch.utils.loggers.ResumableCSVLogger
        save_dir: ${paths.output_dir}
        name: csv
        version: ''
    task_name: default_model_v3
    tags:
    - default_model
    - full
    - v3
    seed: 42
    ckpt_path: last
    init_from: ${paths.root_dir}/experiments/results/default_model_v2/v2.ckpt
    test: false
    monitor: val/rmse_avg
  inference_defaults:
    patch_size: 256
    overlap: 12.0
    sigma: 0.5
    strategy: mean
    refine:
      mode: auto
      neighbours: 16
      tau: 0.05
      threshold: 0.08
      order: 2
      iterations: 1
      chunk_size: 65536
      gate: jet
      gate_quantile: 0.25
    qst_points: null
    precision: auto
  evaluation:
    meshes_val:
      date: '2026-12-16'
      command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false
        baselines=null ckpt=experiments/results/default_model_v3/v3.ckpt '+data.val_source.names=[beast,decimated-knight,decimated-max,halftunnel]'
        shard=i/2 (i = 0, 1; two processes)
      compared_with: 'v1''s and v2''s stored per_shape.csv (same code path; v1 re-run
        on beast/none reproduced its rows bit for bit): python experiments/compare_models.py'
      clouds: 24 (beast, decimated-knight, decimated-max, halftunnel x 6 categories;
        the monitor's meshes left out)
      rmse_avg:
        v1_default_plane_gate: 12.53
        v2_default_plane_gate: 12.65
        v3_default_plane_gate: 12.35
        v3_jet_gate_h0.08: 12.23
        v1_select: 14.46
        v3_select: 14.13
        v3_mean: 13.31
      rmse_v3_jet_gate_h0.08:
        none: 6.51
        low: 10.41
        med: 17.55
        high: 25.75
        gradient: 6.63
        stripes: 6.53
      rmse_v1_default_plane_gate:
        none: 7.1
        low: 10.81
        med: 17.49
        high: 25.63
        gradient: 7.14
        stripes: 6.98
      jet_small_same_clouds:
        none: 6.87
        gradient: 6.88
        stripes: 6.84
      verdict: shipped as the default model (average below v1's with the same inference
        settings, 12.35 vs 12.53; select 14.13 vs 14.46)
    meshes_val_all_66:
      date: '2026-12-16'
      where: experiments/results/meshes_val_v3/ (command in experiments/results/README.md)
      clouds: 66 (11 meshes x 6 categories, 100,000 points, 5,000 scored; baselines
        in the same run)
      rmse_avg:
        shipped_default_jet_gate_h0.08: 12.31
        plane_gate_h0.15: 12.39
        mean: 13.26
        select: 14.05
        pca_medium: 16.17
        v1_select_2026_12_15: 14.43
      rmse_shipped_default:
        none: 6.8
        low: 10.13
        med: 17.95
        high: 25.62
        gradient: 6.67
        stripes: 6.7
      refine_time_share: 2.1 % of the end-to-end time per point (1.5716 -> 1.6044
        ms, same run)

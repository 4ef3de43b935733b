name: 'normalstitch default model (the learned fit on v3: the v3 model frozen + a jet fit head over 64
  patch neighbours; shipped 2026-12-24)'
file: default.ckpt
command: python -m normalstitch.train +experiment=default_model task_name=v3_head_k64 init_from=/work/main/src/normalstitch/pretrained/v3.ckpt
  model.net.qst_points=null model.net.k=20 model.inference.qst_points=null model.inference.overlap=12
  trainer.max_epochs=3 trainer.max_time=00:01:40:00 hydra.run.dir=outputs/v3_head_k64 (the preset of its
  day was default_model_next, the fast_fit recipe; these overrides are conf/experiment/default_model.yaml
  since; OMP_NUM_THREADS=1, NORMALSTITCH_SHARED_DATA=../shared/data)
export: python -m normalstitch.export outputs/v3_head_k64/checkpoints/epoch001-rmse11.02.ckpt src/normalstitch/pretrained/default.ckpt
  --provenance default.yaml (the same weights as the candidate experiments/results/fit_head/v3_head_k64_e1.ckpt)
code_commit: 9620ec0 (the training code and presets; 7fd883e renamed the presets, no value changed)
init_from: 'v3: src/normalstitch/pretrained/v3.ckpt (weights only, frozen; its provenance under chain[-1]).
  The run named it by its absolute path on the training machine (/work/main/...); `config` writes it as
  ${paths.root_dir}/..., the same file'
trained:
  date: '2026-12-24'
  machine: 2-core x86_64 CPU (AMD EPYC, AVX2 only, so precision auto runs float32), torch 2.13.0+cpu,
    one thread; the other core ran inference probes and experiments/choose_refine.py
  wall_minutes: 47
  epochs: 3 (all, cosine over 3)
  steps_per_epoch: 323
  batch_size: 32
  step_seconds: about 1.9-2.3 with the other core busy
  optimizer: Adam 1e-3, cosine over 3 epochs
  head: jet, fit_k 64, fit_iterations 2, tau 0.05, hidden 32, gate threshold 0.08 (18,658 parameters)
  loss: 'the unoriented loss on the head normals and the network normals (expert term off: the experts
    are frozen)'
checkpoint_selection: best val/rmse_avg on the monitor (cow and homer of meshes/val at 100,000 points,
  6 categories, 32 scored points a cloud, the same points as fast_fit's run); the 66-cloud comparison
  below includes those 2 meshes
validation_history:
  epoch_val_rmse_avg:
  - 11.507
  - 11.018
  - 11.021
  the_default_run_same_monitor:
  - 10.939
  - 10.96
  - 11.011
  - 10.846
  - 10.905
selected:
  epoch: 1
  val_rmse_avg: 11.018
inference: 'v3''s own: mean + auto (jet gate 0.08), r=12, QST on all 256 points, precision auto; the head''s
  normals stitched (fit_head: true)'
evaluation_meshes_val_66:
  date: '2026-12-24'
  clouds: all 66 clouds of meshes/val (11 meshes x 6 categories, 100k points, seed 1042), the clouds of
    experiments/results/meshes_val_v3 and lean_head_k64_meshes_val
  command: python -m normalstitch.evaluate ckpt=experiments/results/fit_head/v3_head_k64_e1.ckpt data=meshes
    variants=core renders=false baselines=null shard=k/11
  files: experiments/results/v3_head_k64_meshes_val/ (per_shape_shard*_11.csv, compare_default.md, compare_v3.md)
  mean+auto jet h0.08 (the shipped inference):
    default (v3 + wide jet head):
      none: 6.51
      low: 9.77
      med: 17.93
      high: 25.58
      gradient: 6.44
      stripes: 6.19
      average: 12.07
      clouds: 66
    fast_fit (fast + wide jet head, the default of the morning of 2026-12-24):
      none: 6.5
      low: 9.9
      med: 18.2
      high: 25.95
      gradient: 6.43
      stripes: 6.21
      average: 12.2
      clouds: 66
    v3:
      none: 6.8
      low: 10.13
      med: 17.95
      high: 25.62
      gradient: 6.67
      stripes: 6.7
      average: 12.31
      clouds: 66
  better_than_fast_fit_on: 46 of 66 clouds
  better_than_v3_on: 51 of 66 clouds
  select (average):
    default: 13.02
    fast_fit: 13.28
  verdict: 'shipped as the default: below fast_fit''s (12.20) and v3''s (12.31) average on the 66 clouds
    with the same inference settings, no category worse than v3'
  time:
    command: .venv/bin/python benchmarks/inference_speed.py --sizes 100000 --ckpt src/normalstitch/pretrained/v3.ckpt
      src/normalstitch/pretrained/default.ckpt experiments/results/fit_head/v3_head_k64_e1.ckpt src/normalstitch/pretrained/fast.ckpt
      src/normalstitch/pretrained/v3.ckpt --options saved (default.ckpt was fast_fit then; v3_head_k64_e1
      is this model)
    machine: '2-core x86_64 CPU (AMD EPYC, AVX2 only: precision auto runs float32), 2 idle threads, 2026-12-24'
    ms_per_point_100k:
      v3:
      - 0.754
      - 0.726
      fast_fit: 0.601
      default: 1.111
      fast: 0.254
    relative_to_v3: default 1.5x v3's time (0.65x as fast), fast_fit 0.83x, fast 0.35x
    head_share: about a third of the end-to-end time (network 107.9 s against v3's 70.0-71.7 s, 111.1
      s in all)
wide_fit:
  date: '2026-12-25'
  what: 'the refinement block gains the wide fit on noisy regions (refine.wide_neighbours 256,
    wide_frame_neighbours 32, wide_tau 0.3, wide_threshold 0.25; docs/stitching.md, "The wide
    fit on noisy regions"); no weight changed (bit-identical). The file before it: git show
    2230a87:src/normalstitch/pretrained/default.ckpt'
  export: python -m normalstitch.export src/normalstitch/pretrained/default.ckpt OUT --set refine.wide_neighbours=256
  choice: 'on 24 meshes/train clouds (v3''s stitch of angle-block, armadillo, cycloidal, fertility x
    6 categories), experiments/choose_wide_fit.py: 18.216 -> 18.144 (Med -0.20, High -0.23)'
  evaluation_meshes_val_66:
    method: 'the 33 noisy clouds (low, med, high): experiments/dump_stitched.py --split val --ckpt default --categories low med high --shard i/2, then experiments/eval_cloud_fit.py --wide 256; the 33 clean and density-varied clouds not re-run (their stored figures; on fast''s and fast_net''s stitches the wide fit changes them by at most 0.007)'
    mean+auto jet h0.08: {none: 6.51, low: 9.77, med: 17.93, high: 25.58, gradient: 6.44, stripes: 6.19, average: 12.07}
    mean+auto jet h0.08 + wide fit: {none: 6.51, low: 9.86, med: 17.44, high: 25.03, gradient: 6.44, stripes: 6.19, average: 11.91}
    files: experiments/results/wide_fit/ (experiments/results/README.md, "The wide fit on noisy regions")
wide_head:
  date: '2026-12-25'
  what: 'a wide fit head attached (state_dict wide_head.*, hyper_parameters.wide_head {frame_neighbours:
    32, tau: 0.3, hidden: 32, iterations: 1}): learned per-neighbour weights for the refinement''s
    wide fit (docs/stitching.md, "The learned wide fit"); no network weight changed (bit-identical).
    The file before it: the wide_fit entry''s export of git show 2230a87:src/normalstitch/pretrained/default.ckpt'
  training: '.venv/bin/python experiments/dump_stitched.py --split train --meshes <12 meshes> --categories
    med high --ckpt v3 --out outputs/stitched/v3_train_noisy, then experiments/train_wide_head.py --dumps
    outputs/stitched/v3_train outputs/stitched/v3_train_noisy --holdout angle-block fertility --samples
    20000 --steps 2500 --eval-every 500 --batch 512 --lr 5e-3 --hidden 32 (563,251 wide-stage points of
    32 training clouds: 14 meshes; 3,424 parameters; 10 CPU minutes on one thread); best held-out step
    1500'
  choice: 'on the held-out training meshes angle-block and fertility (12 clouds, 4 noisy): 11.387 ->
    11.336; among four runs (hidden 16 / 32, one or two iterations, batch 128 / 512, a per-cloud loss
    weighting), the lowest held-out score'
  export: python -m normalstitch.export src/normalstitch/pretrained/default.ckpt OUT --wide-head outputs/wide_head_C/wide_head.pt
  evaluation_meshes_val_66:
    method: 'the 33 noisy clouds from the stitch dumps of the wide fit''s measurement (outputs/stitched/dflt_val_noisy),
      experiments/eval_cloud_fit.py --no-cloud-fit --wide 256 --wide-head HEAD; the 33 clean and density-varied
      clouds keep their figures (the head runs only where the wide stage does, which changed them by at
      most 0.007 on fast''s and fast_net''s stitches, all of it on truck)'
    mean+auto jet h0.08 + wide fit: {none: 6.51, low: 9.86, med: 17.44, high: 25.03, gradient: 6.44, stripes: 6.19, average: 11.91}
    mean+auto jet h0.08 + wide fit head: {none: 6.51, low: 9.85, med: 17.45, high: 24.91, gradient: 6.44, stripes: 6.19, average: 11.89}
    files: experiments/results/wide_head/ (experiments/results/README.md, "The learned wide fit")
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
    val_scored_points: 32
    val_scored_refine: ${oc.select:stitch.refine,null}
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
      lr: 0.001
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
      fit_head: jet
      fit_k: 64
      fit_iterations: 2
      fit_tau: 0.05
      fit_hidden: 32
      fit_gate_threshold: 0.08
      freeze_backbone: true
    loss:
      _target_: normalstitch.models.loss.PatchNormalLoss
      squared: true
      normalize: true
      spatial_weight: true
      spatial_temperature: 0.8
      fit_weight: 1.0
      expert_weight: 0.0
    inference:
      patch_size: ${data.patch_size}
      overlap: 12
      patch_mode: ${data.patch_mode}
      sigma: ${stitch.sigma}
      strategy: ${stitch.strategy}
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
      qst_points: null
      precision: auto
      fit_head: true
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
      enable_version_counter: false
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
    max_epochs: 3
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
    max_time: 00:01:40:00
  logger:
    csv:
      _target_: normalstitch.utils.loggers.ResumableCSVLogger
      save_dir: ${paths.output_dir}
      name: csv
      version: ''
  sizes:
    paper_grid:
      large:
        patch_size: 64
        num_patches: 192
        val_num_patches:
        - 192
        - 384
      medium:
        patch_size: 32
        num_patches: 384
        val_num_patches:
        - 384
        - 1024
      small:
        patch_size: 16
        num_patches: 768
        val_num_patches:
        - 768
        - 1536
    lean:
      plain:
        qst_points: null
        k: 20
        qst_point_width: 1024
      qst_quarter:
        qst_points: 16
        k: 20
        qst_point_width: 1024
      k16:
        qst_points: null
        k: 16
        qst_point_width: 1024
      narrow_qst:
        qst_points: null
        k: 20
        qst_point_width: 256
      lean:
        qst_points: 16
        k: 16
        qst_point_width: 256
  task_name: v3_head_k64
  tags:
  - fit_head
  - jet
  seed: 48
  ckpt_path: last
  init_from: ${paths.root_dir}/src/normalstitch/pretrained/v3.ckpt
  test: false
  monitor: val/rmse_avg
  render_errors: 1
chain:
- name: normalstitch default model
  command: python -m normalstitch.train +experiment=default_model hydra.run.dir=outputs/default_model
  export: python -m normalstitch.export outputs/default_model/checkpoints/epoch009-rmse9.70.ckpt src/normalstitch/pretrained/default.ckpt
    --set precision=auto --provenance default.yaml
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
    train: 'meshes/train (10 meshes) + 11 analytic shapes, each in 6 categories (clean, 3 noise levels,
      2 density variants): 126 clouds of 100,000 points'
    never_seen: meshes/val (evaluation only)
    checkpoint_selection: best val/rmse_avg on held-out analytic shapes ellipsoid + box_union (20,000
      points, 6 categories)
  selected:
    epoch: 9
    val_rmse_avg: 9.7
  evaluation:
    meshes_val_inference_defaults:
      date: '2026-12-16'
      command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false (two processes,
        merged by experiments/inference_accuracy_tables.py)
      clouds: 30 (beast, cow, decimated-knight, decimated-max, halftunnel x 6 categories); 48 scored in
        all (None/Med/Gradient of all 11 meshes)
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
      command: python -m normalstitch.evaluate data=pcpnet data.list_file=trainingset_no_noise.txt data.skip_missing=true
      rmse: 15.22
      pca_small: 9.5
      jet_small: 8.68
      note: armadillo is a training mesh; not a held-out figure
- name: normalstitch default model v2 candidate (not shipped)
  file: v2.ckpt
  command: 'python -m normalstitch.train +experiment=default_model_v2 trainer.max_epochs=9 ''trainer.max_time="00:01:35:00"''
    hydra.run.dir=outputs/default_model_v2 (stopped by hand after the epoch-4 validation: epoch 5 could
    not finish and validate inside max_time)'
  export: python -m normalstitch.export outputs/default_model_v2/checkpoints/epoch004-rmse24.16.ckpt experiments/results/default_model_v2/v2.ckpt
    --provenance v2.yaml
  code_commit: 1394d87 (config and training code of the run)
  init_from: 'v1: src/normalstitch/pretrained/default.ckpt of 2026-12-15 (weights only; its provenance
    under chain[0])'
  trained:
    date: '2026-12-16'
    machine: 2-core x86_64 CPU without AVX-512 BF16/AMX, no GPU, torch 2.13.0+cpu; the cores were shared
      with other work for most of the run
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
    train: 'meshes/train (29 meshes: 10 figurines + 19 CAD-like parts) + 9 analytic shapes, each in 6
      categories: 228 clouds of 100,000 points, 32 patches per cloud per epoch'
    never_seen_in_training: meshes/val
    checkpoint_selection: best val/rmse_avg on 4 meshes of meshes/val (cow, homer, screwdriver, truck)
      at 5,000 points, 6 categories; those 4 meshes are therefore left out of the comparison below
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
      command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false baselines=null
        ckpt=v2.ckpt '+data.val_source.names=[beast,decimated-knight,decimated-max,halftunnel]' shard=i/2
        (i = 0, 1; two processes)
      compared_with: v1's per_shape.csv of 2026-12-16 (experiments/results/inference_accuracy/all), same
        code path (v1 re-run on beast/none today reproduced it bit for bit)
      clouds: 24 (beast, decimated-knight, decimated-max, halftunnel x 6 categories; the monitor's meshes
        left out)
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
      verdict: not shipped (average 0.13 higher than v1; better on clean and density-varied clouds, worse
        on medium and high noise)
- name: normalstitch v3 (the default model from 2026-12-16 to 2026-12-24; since then pretrained/v3.ckpt,
    checkpoint="v3")
  file: v3.ckpt (default.ckpt when it was exported)
  command: python -m normalstitch.train +experiment=default_model_v3 hydra.run.dir=outputs/default_model_v3
    (run from a copy of the tree at the code commit, NORMALSTITCH_SHARED_DATA=../shared/data)
  export: python -m normalstitch.export outputs/default_model_v3/checkpoints/epoch005-rmse24.34.ckpt src/normalstitch/pretrained/default.ckpt
    --set precision=auto --set refine.gate=jet --set refine.threshold=0.08 --set refine.gate_quantile=0.25
    --provenance default.yaml
  code_commit: 82fea7c (config and training code of the run)
  init_from: 'v2: experiments/results/default_model_v2/v2.ckpt (weights only; its provenance under chain[-1])'
  trained:
    date: '2026-12-16'
    machine: 2-core x86_64 CPU without AVX-512 BF16/AMX, no GPU, torch 2.13.0+cpu; cores shared with light
      work (refactoring, small tests, one niced inference job) for most of the run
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
    train: 'meshes/train (29 meshes) + 9 analytic shapes, each in 6 categories: 228 clouds of 100,000
      points; 32 patches per cloud per epoch, x1.5 for low noise and x2 for medium/high noise (data.category_weights):
      10,336 patches (323 steps) per epoch'
    never_seen_in_training: meshes/val
    checkpoint_selection: best val/rmse_avg on 4 meshes of meshes/val (cow, homer, screwdriver, truck)
      at 5,000 points, 6 categories; those 4 meshes are therefore left out of the comparison below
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
      command: python -m normalstitch.evaluate data=meshes variants=stitching renders=false baselines=null
        ckpt=experiments/results/default_model_v3/v3.ckpt '+data.val_source.names=[beast,decimated-knight,decimated-max,halftunnel]'
        shard=i/2 (i = 0, 1; two processes)
      compared_with: 'v1''s and v2''s stored per_shape.csv (same code path; v1 re-run on beast/none reproduced
        its rows bit for bit): python experiments/compare_models.py'
      clouds: 24 (beast, decimated-knight, decimated-max, halftunnel x 6 categories; the monitor's meshes
        left out)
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
      verdict: shipped as the default model (average below v1's with the same inference settings, 12.35
        vs 12.53; select 14.13 vs 14.46)
    meshes_val_all_66:
      date: '2026-12-16'
      where: experiments/results/meshes_val_v3/ (command in experiments/results/README.md)
      clouds: 66 (11 meshes x 6 categories, 100,000 points, 5,000 scored; baselines in the same run)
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
      refine_time_share: 2.1 % of the end-to-end time per point (1.5716 -> 1.6044 ms, same run)

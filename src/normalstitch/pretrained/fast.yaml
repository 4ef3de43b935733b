name: 'normalstitch fast model (the lean model since 2026-12-25, shipped 2026-12-24 as fast_cloud.ckpt: fast_fit''s network with its patch fit head moved onto the
  cloud: the same jet head and weights, run once per cloud point on the stitched normals and
  stitched network features instead of in every patch; shipped 2026-12-24, night)'
file: fast.ckpt (fast_cloud.ckpt on 2026-12-24; the export below names the file of its day)
command: 'no training of its own: the weights are fast_fit''s (python -m normalstitch.train
  +experiment=default_model with the recipe_overrides of fast_fit.yaml; that file holds its
  provenance, config and chain)'
export: python -m normalstitch.export fast_fit src/normalstitch/pretrained/fast_cloud.ckpt
  --cloud-fit-from-patch-head --provenance fast_cloud.yaml
code_commit: 5090daf (export --cloud-fit-from-patch-head and the feature stitch)
names: 'the figures below are of 2026-12-24: fast_cloud there is this model, fast is fast_net'
source: 'fast_fit: src/normalstitch/pretrained/fast_fit.ckpt, whose network is fast_net''s with the
  BatchNorm statistics its head training moved (docs/model.md, "The fit head")'
cloud_fit: 'jet, k 64, 2 iterations, tau 0.05, hidden 32, gate threshold 0.08 / quantile 0.25,
  features network (192, stitched as the head''s 96 projections)'
inference: 'fast''s own: mean + auto (jet gate 0.08), r=8, QST on 64 points, precision auto; the
  network''s own normals stitched, then the cloud fit head, then the refinement'
evaluation_meshes_val_66:
  date: '2026-12-24'
  clouds: all 66 clouds of meshes/val (11 meshes x 6 categories, 100k points), the clouds of
    experiments/results/meshes_val_v3, fast_meshes_val and lean_head_k64_meshes_val
  method: 'experiments/dump_stitched.py --split val --ckpt fast_fit --no-fit-head --features (the
    network''s mean stitch and its stitched features, features stored as float16), then
    experiments/eval_cloud_fit.py --init fast_fit (the head and the shipped refinement); the
    library in float32 on one cloud (evaluate, beast none): 10.097 against the dump''s 10.109'
  mean+auto jet h0.08 (the shipped inference):
    fast_cloud: {none: 6.62, low: 9.99, med: 18.18, high: 25.91, gradient: 6.54, stripes: 6.34, average: 12.26}
    fast: {none: 6.81, low: 10.27, med: 18.22, high: 25.94, gradient: 6.7, stripes: 6.71, average: 12.44}
    fast_fit: {none: 6.5, low: 9.9, med: 18.2, high: 25.95, gradient: 6.43, stripes: 6.21, average: 12.2}
    v3: {none: 6.8, low: 10.13, med: 17.95, high: 25.62, gradient: 6.67, stripes: 6.7, average: 12.31}
    default: {none: 6.51, low: 9.77, med: 17.93, high: 25.58, gradient: 6.44, stripes: 6.19, average: 12.07}
  clouds_better: fast 50 of 66, v3 35, fast_fit 24
  files: experiments/results/fast_cloud_meshes_val/ (per_shape.csv, compare.md)
timing_100k:
  date: '2026-12-24'
  machine: 2-core AMD EPYC (AVX2 only, float32), 2 idle threads, one run of benchmarks/inference_speed.py
  ms_per_point: {v3: 0.671, fast_cloud: 0.280, fast: 0.231, fast_fit: 0.530, default: 1.233}
  of_v3: 0.42
  cloud_fit_share: 0.218
  file: benchmarks/README.md, "The patch fit head moved onto the cloud"
timing_100k_2026_12_25:
  machine: 2-core AMD EPYC (AVX2 only, float32), 2 idle threads, one run of benchmarks/inference_speed.py
    --sizes 100000 --ckpt v3 fast fast_net --options saved, after the cloud fit head's gathers
    and workers (commits e23f766, 39caf60; no value changed)
  ms_per_point: {v3: 0.598, fast: 0.260, fast_net: 0.208}
  of_v3: 0.43
  cloud_fit_share: 0.129
  file: benchmarks/README.md, "The cloud fit head, faster"
wide_fit:
  date: '2026-12-25'
  what: 'the refinement block gains the wide fit on noisy regions (refine.wide_neighbours 256,
    wide_frame_neighbours 32, wide_tau 0.3, wide_threshold 0.25; docs/stitching.md, "The wide
    fit on noisy regions"); no weight changed (bit-identical). The file before it: git show
    2230a87:src/normalstitch/pretrained/fast.ckpt'
  export: python -m normalstitch.export src/normalstitch/pretrained/fast.ckpt OUT --set refine.wide_neighbours=256
  choice: 'on 24 meshes/train clouds (v3''s stitch of angle-block, armadillo, cycloidal, fertility x
    6 categories), experiments/choose_wide_fit.py: 18.216 -> 18.144 (Med -0.20, High -0.23)'
  evaluation_meshes_val_66:
    method: 'the dumps of evaluation_meshes_val_66 (fast_fit''s network stitch with its features), then experiments/eval_cloud_fit.py --init fast_fit --wide 256 (the head on the cloud, then the refinement with and without the wide fit)'
    mean+auto jet h0.08: {none: 6.62, low: 9.99, med: 18.18, high: 25.91, gradient: 6.54, stripes: 6.34, average: 12.26}
    mean+auto jet h0.08 + wide fit: {none: 6.62, low: 10.07, med: 17.56, high: 25.19, gradient: 6.54, stripes: 6.34, average: 12.05}
    files: experiments/results/wide_fit/ (experiments/results/README.md, "The wide fit on noisy regions")

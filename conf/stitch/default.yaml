# How patch predictions become per-point normals (docs/stitching.md). The one home of these
# settings: stitched validation (callbacks.stitch_eval) and the inference defaults saved in
# every checkpoint (model.inference) both interpolate this node, so a sweep of
# `stitch.sigma` validates exactly what the checkpoint will ship.
# Defaults chosen on 18 clouds of meshes/train CAD parts the shipped model never trained on
# (angle-block, cycloidal, featuretype x 6 categories, 100k points; never meshes/val):
# `experiments/choose_refine.py`, table in experiments/results/README.md. Rule: the lowest
# average with no category more than 0.1 degrees worse than plain `mean`.
sigma: 0.5            # distance weight, relative to the unit patch radius
strategy: mean        # sign-aligned weighted mean of the candidates; `select` = the paper's best
refine:               # guided fit after stitching (normalstitch.stitching.refine)
  mode: auto          # none | plane | jet | auto (the fit only where the surface tests clean)
  neighbours: 16
  tau: 0.05           # weight exp(-(1 - |n_i . n_j|) / tau): neighbours across edges drop out
  threshold: 0.08     # auto: refine where the gate statistic is below this
  order: 2            # auto's fit: 1 plane, 2 jet
  # auto's clean-surface statistic: `jet` = the lower quartile (gate_quantile) of the
  # neighbours' jet residuals, a local noise level that passes clean edges and curved parts;
  # `plane` = the point's own plane-fit ratio sqrt(l0 / (l1 + l2)) (threshold 0.15 then; what
  # checkpoints without the key use). jet at 0.08 was chosen on meshes/train clouds
  # (experiments/results/README.md, "choose_refine").
  gate: jet
  gate_quantile: 0.25
  iterations: 1
  chunk_size: 65536   # points per batched fit (memory)
  # The wide fit on noisy regions (docs/stitching.md): where a point fails the gate and the
  # median gate statistic of its wide_neighbours nearest points is at least wide_threshold
  # (noise, not a clean edge), a jet over those neighbours, weighted at wide_tau, in the
  # frame of the mean stitched normal of the nearest wide_frame_neighbours. Chosen on 24
  # meshes/train clouds (experiments/results/README.md, "The wide fit on noisy regions");
  # 0 turns it off (what checkpoints without the key do). The shipped default, fast and
  # fast_net carry 256 in their own blocks (measured on meshes/val); here, for training's
  # validation and new checkpoints, it stays 0 until set: it widens a sampled monitor's
  # support about tenfold and, at small patch sizes, a tile's halo (docs/stitching.md).
  # stitch.refine.wide_neighbours=256 turns it on.
  wide_neighbours: 0
  wide_frame_neighbours: 32
  wide_tau: 0.3
  wide_threshold: 0.25

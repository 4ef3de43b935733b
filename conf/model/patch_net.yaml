# The patch-level network and its training (normalstitch.models.module.NormalStitchModule).
# `_recursive_: false`: the module instantiates net/loss/optimizer/scheduler itself and saves
# them as plain hyper-parameters, so checkpoints load without Hydra.
# Ablations: `model.net.variant=basic|multi_branch|full`; every other net key overrides the
# variant's choice (`model.net.use_attention=false`, `model.net.num_experts=5`).
# No scheduler: `model/scheduler=none`; SGD as in the authors' code: `model/optimizer=sgd`.
defaults:
  - optimizer: adam
  - scheduler: step
  - _self_

_target_: normalstitch.models.module.NormalStitchModule
_recursive_: false
scheduler_interval: epoch

net:
  _target_: normalstitch.models.patch_net.PatchNet
  variant: full              # basic | multi_branch | full (Table 1 columns)
  num_experts: null          # null = the variant's (1 basic, 3 otherwise)
  use_qst: true
  use_attention: null        # null = the variant's (only `full`)
  k: 20                      # EdgeConv neighbours (clamped to the patch size)
  dilations: [1, 1, 4, 4]    # one per EdgeConv layer; 4 = take 80 neighbours, keep every 4th
  edge_channels: 64
  num_concat: 3              # per-point feature = last 3 layers -> 192 channels
  head_widths: [64, 32]      # experts and weight branch
  dropout: 0.3
  qst_k: null                # null = k
  qst_points: null           # null = all K; e.g. 64: QST on a subsample (docs/model.md)
  qst_edge_widths: [64, 128]
  qst_point_width: 1024
  qst_fc_widths: [512, 256]
  num_heads: 8
  attention_scale: learnable # sqrt_k (paper) | sqrt_d | learnable (authors); docs/model.md
  feedforward_dim: 0         # 2048 = the authors' encoder layer (about 0.8 M MACs per point)
  residual_norm: true        # residual + post-LayerNorm around the attention (authors)
  attention_dropout: 0.0
  validate_input: true
  fit_head: none             # none | plane | jet: a learned weighted fit per patch point (docs/model.md)
  fit_k: 16                  # neighbours of each fit (itself included)
  fit_iterations: 1          # re-weighted fits in a row, each guided by the last one's normals
  fit_tau: 0.05              # temperature of the hand-set weights the head corrects
  fit_hidden: 32             # width of the head's edge-weight MLP
  fit_gate_threshold: 0.08   # the head's gate starts as refine's jet gate at this level (null: no gate)
  freeze_backbone: false     # train only the fit head (the network before it in eval, no autograd)

loss:
  _target_: normalstitch.models.loss.PatchNormalLoss
  squared: true              # authors' |.|^2; false = the paper's L2 norm
  normalize: true            # unit-normalise expert outputs inside the loss
  spatial_weight: true       # authors' exp(-(d^2/max d^2)/0.8) centre weighting
  spatial_temperature: 0.8
  fit_weight: 1.0            # the fit head's normals, same unoriented loss (when there is a head)
  expert_weight: 1.0         # the experts' term (0 for a frozen backbone: they do not train)

# saved with every checkpoint: the defaults of normalstitch.inference
inference:
  patch_size: ${data.patch_size}
  overlap: ${data.overlap}
  patch_mode: ${data.patch_mode}
  sigma: ${stitch.sigma}     # conf/stitch/ (the same settings as stitched validation)
  strategy: ${stitch.strategy}
  refine: ${stitch.refine}
  qst_points: null           # QST subsample at inference (null/0: all K); docs/stitching.md
  precision: "32"            # "32" | bf16 (autocast) | auto (bf16 where native) at inference
  fit_head: true             # a network with a fit head stitches the head's normals (false: its own)

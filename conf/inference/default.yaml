# @package _global_
# The inference settings predict and evaluate share (both list `inference: default` in their
# defaults; their own keys follow). `null` everywhere means "the checkpoint's": every
# checkpoint carries the inference settings it was validated with (model.inference).
ckpt: null            # null: the model shipped with the package; or a path, or a shipped name (fast)
patch_size: null      # null: the checkpoint's
overlap: null         # null: the checkpoint's
num_patches: null     # M directly, overrides overlap
patch_mode: null      # euclidean | geodesic (null: the checkpoint's; euclidean if it has none)
batch_size: 64        # patches per network call (memory bound)
sigma: null           # distance-weight bandwidth, relative to the patch radius (null: the checkpoint's)
strategy: null        # select | mean (null: the checkpoint's)
refine: null          # none | plane | jet | auto, or {mode: auto, threshold: 0.1, ...}
                      # (null: the checkpoint's; docs/stitching.md "Guided refinement")
device: null          # null: cuda if available, else cpu
seed: 0               # seeds the farthest-point sampling of the patch centres
qst_points: null      # QST subsample per patch (0 = all K; null: the checkpoint's)
precision: null       # "32" | bf16 | auto (null: the checkpoint's)
fit_head: null        # false: a fit-head checkpoint stitches its network's own normals (null: the checkpoint's)
cloud_fit: null       # false: skip a checkpoint's cloud fit head (stitch -> refinement; null: the checkpoint's)
wide_head: null       # false: the wide fit's hand-set weights instead of a checkpoint's learned ones (null: the checkpoint's)

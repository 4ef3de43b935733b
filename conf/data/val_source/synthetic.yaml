# Held-out analytic shapes (SyntheticSource): data.val_shapes in data.val_categories, sampled
# with data.val_seed.
_target_: normalstitch.data.sources.SyntheticSource
shapes: ${data.val_shapes}
num_points: ${data.val_points_per_shape}
categories: ${data.val_categories}
eval_points: ${data.eval_points}
seed: ${data.val_seed}
cache_dir: ${data.cache_dir}

# Analytic shapes (SyntheticSource): data.train_shapes in data.train_categories.
_target_: normalstitch.data.sources.SyntheticSource
shapes: ${data.train_shapes}
num_points: ${data.points_per_shape}
categories: ${data.train_categories}
eval_points: ${data.eval_points}
seed: ${data.seed}
cache_dir: ${data.cache_dir}

# Every mesh of <data.meshes_root>/train (MeshSource; `+data.train_source.names=[a,b]` keeps
# some), in data.train_categories.
_target_: normalstitch.data.sources.MeshSource
root: ${data.meshes_root}/train
num_points: ${data.points_per_shape}
categories: ${data.train_categories}
eval_points: ${data.eval_points}
seed: ${data.seed}
cache_dir: ${data.cache_dir}

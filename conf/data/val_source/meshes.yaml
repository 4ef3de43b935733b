# Every mesh of <data.meshes_root>/val (MeshSource; `+data.val_source.names=[a,b]` keeps
# some), in data.val_categories, sampled with data.val_seed.
_target_: normalstitch.data.sources.MeshSource
root: ${data.meshes_root}/val
num_points: ${data.val_points_per_shape}
categories: ${data.val_categories}
eval_points: ${data.eval_points}
seed: ${data.val_seed}
cache_dir: ${data.cache_dir}

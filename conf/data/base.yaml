# Keys shared by every data config (synthetic, meshes, pcpnet): the datamodule target and
# every size/seed key, at the top level so `conf/scale/` and sweeps override them in one
# place. Sources interpolate these keys, never copy them. Not meant to be used alone.
_target_: normalstitch.data.datamodule.PatchDataModule

points_per_shape: 100000   # PCPNet clouds have 100k points
eval_points: 5000          # PCPNet evaluates 5,000 points per shape
patch_size: 256            # K
num_patches: null          # M FPS centres per eval shape; when set, it wins over overlap
overlap: 12                # target r = M K / N (paper: 12-24)
val_num_patches: null      # [M1, M2, ...]: stitch val/test with each count (keys @M<count>);
                           # null: the one set of num_patches/overlap
batch_size: 128            # paper/code: 128 for K=256
val_batch_size: 256
patches_per_shape: 3840    # code: 3,840 random patches per shape per epoch for K=256
category_weights: null     # {category: w}: w x patches_per_shape patches of each such
                           # training cloud (e.g. {med: 2, high: 2}); unnamed categories 1
augment_rotation: false    # the authors' code trains without augmentation
num_workers: 0
seed: ${seed}
val_seed: 1042             # held-out clouds are sampled with a different seed
cache_dir: ${paths.cache_dir}

train_shapes: [sphere, cylinder, cone, torus, box, icosahedron, star_sharp, sheet]
val_shapes: [ellipsoid, capsule, box_union, octahedron, star_smooth, paraboloid]
train_categories: [none, low, med, high]
val_categories: [none, low, med, high, gradient, stripes]


# Keys shared by every data config (synthetic, meshes, mixed, pcpnet): the datamodule target,
# every size/seed key and the data folders, at the top level so `conf/scale/` and sweeps
# override them in one place. The sources of each split are the groups train_source/,
# val_source/ and test_source/ (one file per kind of source, selected by the data configs,
# or on the command line: `data/val_source=pcpnet`); they interpolate these keys, never
# copy them. Not meant to be used alone.
_target_: normalstitch.data.datamodule.PatchDataModule

points_per_shape: 100000   # PCPNet clouds have 100k points
eval_points: 5000          # PCPNet evaluates 5,000 points per shape
patch_size: 256            # K
num_patches: null          # M FPS centres per eval shape; when set, it wins over overlap
overlap: 12                # target r = M K / N (paper: 12-24)
patch_mode: euclidean      # inference patch members: euclidean (K nearest, the paper) |
                           # geodesic (K closest along a kNN graph: no straddling of sheets)
val_num_patches: null      # [M1, M2, ...]: stitch val/test with each count (keys @M<count>);
                           # null: the one set of num_patches/overlap
val_scored_points: null    # score each validation cloud on a seeded sample of this many of its
                           # eval points, running only the patches they (and their refinement
                           # neighbourhoods) need: the full-cloud score of a sample, e.g. a
                           # monitor at 100k points for ~1/4 of the cost; null: every point
# the refinement validation is stitched with (decides the neighbourhood the cut patch sets
# keep); conf/stitch/ is its one home, evaluate.yaml has none (it never cuts)
val_scored_refine: ${oc.select:stitch.refine,null}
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

# What the generated sources (train_source/ and val_source/ synthetic, meshes) draw.
# The analytic shape lists are those every scale=cpu figure in the docs was measured with;
# data configs that need others (mixed.yaml) set their own.
train_shapes: [sphere, cylinder, box, torus, icosahedron, sheet]
val_shapes: [ellipsoid, box_union]
train_categories: [none, low, med, high]
val_categories: [none, low, med, high, gradient, stripes]
# validation clouds may be smaller than training clouds (a cheaper monitor)
val_points_per_shape: ${data.points_per_shape}

# Data folders: mesh splits are <meshes_root>/train and <meshes_root>/val; the PCPNet
# benchmark folder holds NAME.xyz/.normals/.pidx and lists/ (a full copy of the dataset, or
# the shared folder, which holds armadillo100k only)
meshes_root: ${paths.shared_data_dir}/meshes
pcpnet_root: ${paths.shared_data_dir}/pcpnet
# PCPNet list files, in <pcpnet_root>/lists/ (or paths), named as the dataset ships them
train_list: trainingset_whitenoise.txt     # 8 shapes x 4 noise levels
val_list: validationset_whitenoise.txt     # 3 shapes x 4 noise levels
test_list: testset_all.txt                 # 19 shapes x 6 categories (the paper's tables)
# true: listed shapes whose files are absent are skipped with a warning; false: a clear
# error names them
skip_missing: false

test_source: null          # null: test on the validation shapes

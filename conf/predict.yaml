# python -m normalstitch.predict input=cloud.ply output=cloud_normals.ply [ckpt=PATH]
defaults:
  - paths: default
  # the log goes to the terminal only, so that predict writes nothing but its output
  # (`hydra/job_logging=default hydra.run.dir=DIR` keeps a predict.log in DIR)
  - override hydra/job_logging: stdout
  - _self_

input: ???            # any format normalstitch.io reads (.xyz .txt .ply .off .obj .las .laz .pcd .npy .npz .pwn)
output: ???           # .ply (x y z nx ny nz), .xyz/.txt (six columns), .npy, .npz, .pcd, .las/.laz
ckpt: null            # null: the model shipped with the package; or a path, or a shipped name (fast)
method: network       # network, or a classical baseline by name: jet_k18, pca_k30, jet_medium, ... (<pca|jet>_k<count> or _small/_medium/_large)
patch_size: null      # null: the checkpoint's
overlap: null         # null: the checkpoint's
num_patches: null     # M directly, overrides overlap
batch_size: 64        # patches per network call (memory bound)
sigma: null           # distance-weight bandwidth, relative to the patch radius (null: the checkpoint's)
strategy: null        # select | mean (null: the checkpoint's)
refine: null          # none | plane | jet | auto, or {mode: auto, threshold: 0.1, ...}
                      # (null: the checkpoint's; docs/stitching.md "Guided refinement")
orient: none          # none | up | mst, or {mode: viewpoint, viewpoint: [x, y, z]} (a sensor
                      # position, file coordinates; default the origin), {mode: direction,
                      # direction: [0, 0, 1]}; mst: {mode: mst, neighbours: 10}
device: null          # null: cuda if available, else cpu
seed: 0               # seeds the farthest-point sampling of the patch centres
qst_points: null      # QST subsample per patch (0 = all K; null: the checkpoint's)
patch_mode: null      # euclidean | geodesic (null: the checkpoint's)
precision: null       # "32" | bf16 | auto (null: the checkpoint's)
fit_head: null        # false: a fit-head checkpoint stitches its network's own normals (null: the checkpoint's)
progress: true         # a bar with the planned patch count and an ETA
keep_attributes: true  # the output keeps the input's fields (LAS records and VLRs, PCD rgb
                       # and organisation, PLY properties and faces); false: a plain file
confidence: false      # true: add a per-point `confidence` field in [0, 1] (candidate
                       # agreement; not in .xyz/.txt/.npy, which hold six columns)
normal_names: default  # default (nx ny nz; PCD normal_x ...) | pdal (NormalX NormalY NormalZ, Curvature: PDAL's filters.normal)
curvature: false       # true: add a per-point curvature field, the surface variation l0/(l0+l1+l2) as PDAL/CloudCompare
curvature_neighbours: 16  # neighbours of that curvature

hydra:
  run:
    dir: .              # no outputs/ folder: with no .hydra/ and no log file nothing lands here
  output_subdir: null
  job:
    chdir: false

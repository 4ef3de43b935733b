# python -m normalstitch.predict input=cloud.ply output=cloud_normals.ply [ckpt=PATH]
defaults:
  - paths: default
  - inference: default   # the settings shared with evaluate (conf/inference/default.yaml)
  - _self_
  # `trainer=ddp_cpu` (a training preset, conf/trainer/) replaces `trainer: null` below,
  # so it comes after _self_
  - trainer: null
  # the log goes to the terminal only, so that predict writes nothing but its output
  # (`hydra/job_logging=default hydra.run.dir=DIR` keeps a predict.log in DIR)
  - override hydra/job_logging: stdout

input: ???            # any format normalstitch.io reads (.xyz .txt .ply .off .obj .las .laz .pcd .npy .npz .pwn);
                      # many files (with output_dir=): a folder, a glob 'tiles/*.laz', @list.txt
                      # (a path a line, relative to the list; # comments) or [a.laz,b.laz]
output: ???           # .ply (x y z nx ny nz), .xyz/.txt (six columns), .npy, .npz, .pcd, .las/.laz
output_dir: null      # many files: each output is output_dir/<input name> (folder created;
                      # recursive=true keeps the subfolders); existing outputs are skipped
format: null          # with output_dir: the outputs' format (ply, laz, pcd, ...); null: each input's own
overwrite: false      # with output_dir: true redoes the files whose output exists (false: skipped, so a killed run resumes)
recursive: false      # a folder input: true takes the files of its subfolders too
method: network       # network, or a classical baseline by name: jet_k18, pca_k30, jet_medium, ... (<pca|jet>_k<count> or _small/_medium/_large)
orient: none          # none | up | mst, or {mode: viewpoint, viewpoint: [x, y, z]} (a sensor
                      # position, file coordinates; default the origin), {mode: direction,
                      # direction: [0, 0, 1]}; mst: {mode: mst, neighbours: 10}
progress: true         # a bar with the planned patch count and an ETA (many files: one bar
                       # over all, in points or bytes, with the current file)
keep_attributes: true  # the output keeps the input's fields (LAS records and VLRs, PCD rgb
                       # and organisation, PLY properties and faces); false: a plain file
confidence: false      # true: add a per-point `confidence` field in [0, 1] (candidate
                       # agreement; not in .xyz/.txt/.npy, which hold six columns)
normal_names: default  # default (nx ny nz; PCD normal_x ...) | pdal (NormalX NormalY NormalZ, Curvature: PDAL's filters.normal)
curvature: false       # true: add a per-point curvature field, the surface variation l0/(l0+l1+l2) as PDAL/CloudCompare
curvature_neighbours: 16  # neighbours of that curvature
max_points_in_memory: null  # a LAS/LAZ or .npy input with more points is streamed in spatial tiles with
                       # halos (memory bounded by the tile, output in the input's order, every field
                       # kept; docs/predict.md "Giant files in tiles"); null: read whole
work_dir: null         # the tiles' temporary files (about 70 bytes a point); null: beside the output;
                       # with trainer=multinode a folder every machine sees
trainer: null          # ddp_cpu (2 CPU processes) | ddp (every GPU) | multinode | cpu: with output_dir
                       # the files, with a file above max_points_in_memory its tiles, split over
                       # Lightning's processes, the same outputs and summary; null: one process
                       # (docs/predict.md "More than one process")

hydra:
  run:
    dir: .              # no outputs/ folder: with no .hydra/ and no log file nothing lands here
  output_subdir: null
  job:
    chdir: false

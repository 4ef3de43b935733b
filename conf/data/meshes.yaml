# Real meshes from <data.meshes_root> (../shared/data/meshes: train/ and val/ splits), sampled
# like PCPNet (area-weighted points, face normals as ground truth), with the protocol's
# categories.
defaults:
  - base
  - train_source: meshes
  - val_source: meshes
  - _self_

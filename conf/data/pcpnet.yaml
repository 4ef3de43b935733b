# The PCPNet benchmark (Guerrero et al. 2018) as published, in the authors' splits: train on
# the training list, select checkpoints on the validation list, test on the test list (the
# paper's protocol; never select on the test list). A full copy of the dataset:
#   data=pcpnet data.pcpnet_root=/path/to/pcpnet
# The shared folder holds armadillo100k only, so its lists cannot train here; it evaluates
# with `python -m normalstitch.evaluate data=pcpnet data.test_list=trainingset_no_noise.txt
# data.skip_missing=true`.
defaults:
  - base
  - train_source: pcpnet
  - val_source: pcpnet
  - test_source: pcpnet
  - _self_
# The lists (data.train_list, val_list, test_list) and data.skip_missing are in base.yaml,
# so a PCPNet source can serve one split of another data config (`data/val_source=pcpnet`).

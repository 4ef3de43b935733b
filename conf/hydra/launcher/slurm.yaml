# SLURM through submitit: `python -m normalstitch.train -m hydra/launcher=slurm +experiment=...`
# Each job of the sweep becomes one SLURM job. Needs the optional plugin
# (`pip install -e ".[cluster]"` = hydra-submitit-launcher); without it, selecting this
# config fails with "Could not load 'hydra/launcher/submitit_slurm'". Nothing else in the
# tree refers to it, so the default (local) launcher never needs the plugin.
# Multi-node jobs: add `trainer=multinode hydra.launcher.nodes=2`.
defaults:
  - submitit_slurm

timeout_min: 1440
nodes: 1
gpus_per_node: 1
# Lightning's SLURM environment expects one task per GPU.
tasks_per_node: ${.gpus_per_node}
cpus_per_task: 8
mem_gb: 64
partition: null
submitit_folder: ${hydra.sweep.dir}/.submitit/%j

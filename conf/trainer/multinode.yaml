# Several machines x several GPUs: `trainer=multinode`. Lightning reads ranks from the
# cluster environment (SLURM, torchrun/TorchElastic or MASTER_ADDR/NODE_RANK env vars);
# num_nodes and devices must match what the scheduler started, so they come from the
# environment too: NUM_NODES, else SLURM_NNODES, else 1; GPUS_PER_NODE, else
# SLURM_NTASKS_PER_NODE, else all visible GPUs. With SLURM use one task per GPU
# (`hydra/launcher=slurm` sets tasks_per_node = gpus_per_node).
defaults:
  - ddp

num_nodes: ${oc.decode:${oc.env:NUM_NODES,${oc.env:SLURM_NNODES,1}}}
devices: ${oc.decode:${oc.env:GPUS_PER_NODE,${oc.env:SLURM_NTASKS_PER_NODE,auto}}}

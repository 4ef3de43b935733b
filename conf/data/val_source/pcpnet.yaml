# The PCPNet validation list (PCPNetSource): what checkpoints are selected on.
_target_: normalstitch.data.sources.PCPNetSource
root: ${data.pcpnet_root}
list_file: ${data.val_list}
eval_points: ${data.eval_points}
skip_missing: ${data.skip_missing}

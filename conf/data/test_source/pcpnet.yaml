# The PCPNet test list (PCPNetSource): the paper's tables (`train ... test=true`, and `evaluate`'s default split).
_target_: normalstitch.data.sources.PCPNetSource
root: ${data.pcpnet_root}
list_file: ${data.test_list}
eval_points: ${data.eval_points}
skip_missing: ${data.skip_missing}

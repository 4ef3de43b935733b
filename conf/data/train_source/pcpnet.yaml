# The PCPNet training list (PCPNetSource): the benchmark's clouds read as published.
_target_: normalstitch.data.sources.PCPNetSource
root: ${data.pcpnet_root}
list_file: ${data.train_list}
eval_points: ${data.eval_points}
skip_missing: ${data.skip_missing}

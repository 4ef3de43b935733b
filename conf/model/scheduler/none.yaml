# Constant learning rate: `model/scheduler=none` (a group cannot be set to null from the
# command line; `~model/scheduler` works too). The module treats a null `_target_` as no scheduler.
_target_: null

# The authors' code: SGD with momentum 0.9 and weight decay 1e-4.
_target_: torch.optim.SGD
_partial_: true
lr: 0.01
momentum: 0.9
weight_decay: 1.0e-4

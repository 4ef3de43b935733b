# The paper says "Adam, base learning rate 0.1"; 0.1 diverges for Adam, so 1e-3 (Adam's usual
# rate). `model/optimizer=sgd` gives the authors' code.
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
weight_decay: 0.0

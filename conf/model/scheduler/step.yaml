# Halve the learning rate every 50 epochs (the authors' step decay).
_target_: torch.optim.lr_scheduler.StepLR
_partial_: true
step_size: 50
gamma: 0.5

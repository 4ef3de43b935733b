# Cosine decay to eta_min over the whole run (one period = trainer.max_epochs epochs).
_target_: torch.optim.lr_scheduler.CosineAnnealingLR
_partial_: true
T_max: ${trainer.max_epochs}
eta_min: 1.0e-6

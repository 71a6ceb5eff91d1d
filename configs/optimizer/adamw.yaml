# Adam with decoupled weight decay (torch.optim.AdamW): the decay does not pass through Adam's scaling
_target_: torch.optim.AdamW
_partial_: true
lr: 1.0e-3
weight_decay: 1.0e-2

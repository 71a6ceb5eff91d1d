# weight_decay is an L2 penalty added to the gradient (torch.optim.Adam), the paper's L2 regularisation
_target_: torch.optim.Adam
_partial_: true
lr: 1.0e-3
weight_decay: 1.0e-4

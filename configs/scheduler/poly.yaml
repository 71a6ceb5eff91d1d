# lr * (1 - step / max_steps) ^ power, stepped every iteration
_target_: torch.optim.lr_scheduler.PolynomialLR
_partial_: true
total_iters: ${trainer.max_steps}
power: 0.9

# One cycle (Smith & Topin): warm up from max_lr / div_factor to max_lr over pct_start of the steps, then cosine
# down to max_lr / final_div_factor at trainer.max_steps; stepped every iteration. max_lr replaces optimizer.lr.
_target_: torch.optim.lr_scheduler.OneCycleLR
_partial_: true
max_lr: 3.0e-3
total_steps: ${trainer.max_steps}
pct_start: 0.1
anneal_strategy: cos
div_factor: 25.0
final_div_factor: 100.0
cycle_momentum: false

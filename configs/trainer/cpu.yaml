# Lightning Trainer. Several processes: trainer.devices=2 trainer.strategy=ddp (gloo on CPU);
# GPUs / nodes: trainer=gpu trainer.devices=8 trainer.num_nodes=2
_target_: lightning.pytorch.Trainer
accelerator: cpu
devices: 1
num_nodes: 1
strategy: auto
precision: 32-true
max_steps: 200               # iterations (batches); the paper: 85000 (w=0.5) / 165000 (w=1.0) at batch 32
max_epochs: -1
val_check_interval: 100      # validate (and checkpoint) every this many iterations
check_val_every_n_epoch: null
limit_val_batches: 1.0
limit_test_batches: 1.0
num_sanity_val_steps: 0
log_every_n_steps: 10
gradient_clip_val: null
deterministic: false
enable_progress_bar: true

# Distributed data parallel on this machine's CPU cores (gloo): trainer=ddp [trainer.devices=N]; on GPUs
# add trainer.accelerator=gpu (or trainer=gpu trainer.strategy=ddp trainer.devices=N)
defaults:
  - cpu
strategy: ddp
devices: 2

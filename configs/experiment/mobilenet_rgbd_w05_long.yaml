# @package _global_
# RGB-D MobileNet w=0.5, the demo's recipe on a longer CPU schedule: python train.py experiment=mobilenet_rgbd_w05_long
# 2000 iterations of batch 8 on 160x160 crops (2.2x the demo's 900), validated every 250 on every 3rd frame of the
# validation rooms. Measured (one run, 15.0 min on 2 cores): test rooms 82.7 / 65.6% before the CRF, 87.5 / 73.3%
# after it (README).
defaults:
  - mobilenet_rgbd_w05
  - _self_

datamodule:
  eval_every_n: 3
trainer:
  max_steps: 2000
  val_check_interval: 250

# @package _global_
# RGB-D MobileNet w=0.5, the demo's recipe on a longer CPU schedule: python train.py experiment=mobilenet_rgbd_w05_long
# 2000 iterations of batch 8 on 160x160 crops (2.2x the demo's 900), validated every 250 on every 3rd frame of the
# validation rooms (not measured yet).
defaults:
  - mobilenet_rgbd_w05
  - _self_

datamodule:
  eval_every_n: 3
trainer:
  max_steps: 2000
  val_check_interval: 250

# @package _global_
# RGB-D MobileNet w=1.0 with the demo's recipe on a longer CPU schedule: python train.py experiment=mobilenet_rgbd_w1_long
# 2000 iterations of batch 8, about 3x the work per step of w=0.5; validated every 250 on every 3rd validation frame.
defaults:
  - mobilenet_rgbd_w05
  - override /model: mobilenet_rgbd_w1
  - _self_

datamodule:
  eval_every_n: 3
trainer:
  max_steps: 2000
  val_check_interval: 250

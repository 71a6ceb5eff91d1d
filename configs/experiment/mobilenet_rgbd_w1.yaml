# @package _global_
# RGB-D MobileNet w=1.0 (orb-slam-cnn paper, section 3): python train.py experiment=mobilenet_rgbd_w1
# Small CPU schedule. The paper's: datamodule.batch_size=32 trainer.max_steps=165000 trainer.val_check_interval=5000
defaults:
  - override /model: mobilenet_rgbd_w1

datamodule:
  batch_size: 8
trainer:
  max_steps: 100
  val_check_interval: 50

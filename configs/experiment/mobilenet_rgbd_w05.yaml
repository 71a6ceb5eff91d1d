# @package _global_
# RGB-D MobileNet w=0.5 (orb-slam-cnn paper, section 3): python train.py experiment=mobilenet_rgbd_w05
# Small CPU schedule. The paper's: datamodule.batch_size=32 trainer.max_steps=85000 trainer.val_check_interval=5000
defaults:
  - override /model: mobilenet_rgbd_w05

datamodule:
  batch_size: 8
trainer:
  max_steps: 200
  val_check_interval: 100

# @package _global_
# RGB-D MobileNet w=0.5 with the orb-slam-cnn paper's recipe (section 3): python train.py experiment=mobilenet_rgbd_w05_paper
# Adam 1e-3 with poly decay, batch 32, 85000 iterations, random 224x224 crops rescaled by area 0.25-1.0, class
# weights inversely proportional to frequency. Days on a CPU: meant for trainer=gpu. The CPU demo is
# experiment=mobilenet_rgbd_w05.
defaults:
  - override /model: mobilenet_rgbd_w05
  - override /optimizer: adam
  - override /scheduler: poly

datamodule:
  batch_size: 32
  crop_size: [224, 224]
  scale_area: [0.25, 1.0]
module:
  class_weight_power: 1.0
trainer:
  max_steps: 85000
  val_check_interval: 5000

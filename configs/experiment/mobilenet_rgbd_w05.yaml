# @package _global_
# RGB-D MobileNet w=0.5 (orb-slam-cnn paper, section 3), the CPU demo's recipe: python train.py experiment=mobilenet_rgbd_w05
# A short schedule that learns fast: one cycle (warm-up, then cosine decay) to a peak LR of 3e-3 with Adam, class
# weights by the square root of inverse frequency (plain inverse frequency weighted walls and floors 250x below
# sinks and read floors as tables), training frames decoded once and kept in memory, validation on every 6th
# frame of the validation rooms. 160x160 crops cost half of 224x224 ones: 600 of them reached 74.4 / 43.9% on the
# test rooms where 300 at 224 reached 68.2 / 40.7%, and 900 reach 78.4-80.5 / 50.9-60.5% over three seeds (README, "What make demo did"). The paper's recipe is experiment=mobilenet_rgbd_w05_paper; a longer CPU schedule
# is experiment=mobilenet_rgbd_w05_long.
defaults:
  - override /model: mobilenet_rgbd_w05
  - override /optimizer: adam
  - override /scheduler: onecycle

datamodule:
  batch_size: 8
  crop_size: [160, 160]
  eval_every_n: 6
module:
  class_weight_power: 0.5
trainer:
  max_steps: 900
  val_check_interval: 300

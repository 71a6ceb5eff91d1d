# @package _global_
# MobileNetV2-PSPNet (mobilenetv2-pspnet paper, II.B / III.A): python train.py experiment=pspnet_mbv2
# Small CPU schedule. The paper's setting: datamodule.batch_size=32 optimizer.lr=0.001, e.g. trainer.max_steps=85000
defaults:
  - override /model: pspnet_mbv2

model:
  aux: true
datamodule:
  batch_size: 8
trainer:
  max_steps: 100
  val_check_interval: 50

# @package _global_
# The MobileNetV2-PSPNet of the second paper on ADE20K's 150 classes, RGB only:
#   python train.py experiment=pspnet_mbv2_ade20k data.root=ADEChallengeData2016 output_dir=DIR
# The paper: batch 32, lr 0.001 on a GPU (trainer=gpu datamodule.batch_size=32 trainer.max_steps=...); the default
# here is a short CPU schedule. Validation and test are the benchmark's validation images.
defaults:
  - override /data: ade20k
  - override /classes: ade20k
  - override /model: pspnet_mbv2

model:
  in_channels: 3
  aux: true
optimizer:
  lr: 0.001
datamodule:
  batch_size: 8
  splits:
    train: [training]
    val: [validation]
    test: [validation]
trainer:
  max_steps: 200
  val_check_interval: 100

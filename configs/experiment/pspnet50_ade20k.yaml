# @package _global_
# PSPNet-50 on ADE20K's 150 classes, RGB only: the reference row beside experiment=pspnet_mbv2_ade20k in the second
# paper's Table I:
#   python train.py experiment=pspnet50_ade20k data.root=ADEChallengeData2016 output_dir=DIR
#   python evaluate.py task=compare_models ckpt_paths=[MBV2.ckpt,R50.ckpt] data=ade20k data.root=... classes=ade20k
# The dilated ResNet-50 at output stride 8 is ~20x the MobileNets' work: the default is a few CPU steps; the
# benchmark's schedule needs a GPU (trainer=gpu datamodule.batch_size=16 trainer.max_steps=150000, as PSPNet's).
defaults:
  - override /data: ade20k
  - override /classes: ade20k
  - override /model: pspnet50

model:
  in_channels: 3
  aux: true
datamodule:
  batch_size: 4
  splits:
    train: [training]
    val: [validation]
    test: [validation]
trainer:
  max_steps: 20
  val_check_interval: 20
  limit_val_batches: 10
  limit_test_batches: 10

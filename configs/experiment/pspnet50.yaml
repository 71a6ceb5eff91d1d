# @package _global_
# PSPNet-50, the reference row of the PSPNet paper's table: python train.py experiment=pspnet50
# Small CPU schedule (ResNet-50 at output stride 8 is ~20x the MobileNets' work); batch 32 and tens of
# thousands of iterations need a GPU: trainer=gpu datamodule.batch_size=32 trainer.max_steps=85000
defaults:
  - override /model: pspnet50

datamodule:
  batch_size: 4
trainer:
  max_steps: 20
  val_check_interval: 20
  limit_val_batches: 10
  limit_test_batches: 10

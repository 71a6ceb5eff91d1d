# @package _global_
# python train.py debug=overfit: the same two training batches over and over (Lightning's overfit_batches); a model
# and loss that can learn drive the training loss towards zero.
trainer:
  overfit_batches: 2
  max_steps: 60
  val_check_interval: 2
  log_every_n_steps: 1
datamodule:
  augment: false    # the same pixels every time: no random rescale, crop or flip

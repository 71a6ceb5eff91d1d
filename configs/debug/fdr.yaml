# @package _global_
# python train.py debug=fdr: one batch of training, validation and test (Lightning's fast_dev_run), to see that a
# config runs end to end; Lightning writes no checkpoint and logs nothing.
trainer:
  fast_dev_run: true
  enable_progress_bar: false

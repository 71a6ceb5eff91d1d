# @package _global_
# python evaluate.py task=compare_models ckpt_paths=[a.ckpt,b.ckpt,...] data=<dataset> output_dir=DIR
# The PSPNet paper's table for our models: pixel accuracy, mIoU, ms per image on this machine, size in MB.
ckpt_paths: []
task:
  name: compare_models
  run:
    _target_: semmap.tasks.compare_models.run
    _partial_: true
  names: null        # a display name per checkpoint; null = architecture and width
  split: test        # the checkpoints' train | val | test scenes (all must agree), or null = every frame
  threads: null

# @package _global_
# python evaluate.py task=inspect data=<dataset> data.root=DIR output_dir=OUT
task:
  name: inspect
  run:
    _target_: semmap.tasks.inspect.run
    _partial_: true
  sheet_frames: 6     # frames on the contact sheet

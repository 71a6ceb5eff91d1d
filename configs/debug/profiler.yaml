# @package _global_
# python train.py debug=profiler: a short run with Lightning's simple profiler; the time of each hook is written to
# DIR/fit-profile.txt (and printed at the end).
trainer:
  max_steps: 20
  val_check_interval: 10
  profiler:
    _target_: lightning.pytorch.profilers.SimpleProfiler
    dirpath: ${output_dir}
    filename: profile

# @package _global_
# python evaluate.py task=crf_table reports=[DIR1/report.json,DIR2/report.json,...] output_dir=DIR
# The paper's Table 1 (pre-/post-CRF overall and per-class accuracy) from task=segmentation reports, one per
# model and split.
reports: []
task:
  name: crf_table
  run:
    _target_: semmap.tasks.crf_table.run
    _partial_: true

# @package _global_
# python evaluate.py task=trajectory est=FILE ref=FILE [align=se3|sim3|none] output_dir=DIR
# ATE and RPE as evo_ape / evo_rpe compute them (evo's association within 0.01 s unless max_dt is set).
est: ???            # estimated trajectory file (TUM, 4x4 rows, KITTI or Redwood .log)
ref: ???            # reference (ground-truth) trajectory file
align: se3          # se3 | sim3 (monocular, unknown scale) | none
max_dt: 0.01        # seconds: pose pairs further apart in time are not matched
rpe_delta: 1        # frames between the two poses of a relative pose error
est_format: null    # tum | rows4x4 | kitti | redwood; null = detected from the file
ref_format: null
fps: 30.0           # timestamps index / fps for formats without timestamps
task:
  name: trajectory
  run:
    _target_: semmap.tasks.trajectory.run
    _partial_: true

# @package _global_
# python evaluate.py task=track data=<dataset> poses=orb output_dir=DIR
# Runs a pose source over the sequence; writes its trajectory (TUM), the map points (PLY, poses=orb) and
# ATE / RPE against the dataset's ground truth (per scene and tracking segment, each aligned, then pooled).
align: se3          # se3 | sim3 | none (poses=orb anchors each segment at its first ground-truth pose)
max_dt: 0.01        # seconds (the tracked frames are the ground-truth frames: their stamps are equal)
rpe_delta: 1        # frames
task:
  name: track
  progress: true
  run:
    _target_: semmap.tasks.track.run
    _partial_: true

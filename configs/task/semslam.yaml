# @package _global_
# python evaluate.py task=semslam data=... labels=gt|gt_noisy|segmenter|none [poses=semslam|gt|file|orb] output_dir=DIR
# Online Sem-SLAM over one scene: each frame tracked against the field (poses=semslam, the default; poses=gt|file|orb
# give the poses and only mapping runs), the field mapped every mapper.mapping.every frames. Writes DIR/trajectory.txt
# (TUM), DIR/checkpoints/last.ckpt (a field checkpoint: map.semslam.ckpt_path=), DIR/mesh.ply, DIR/figures/,
# DIR/report.json, report.md and report.html. Settings of the loop: mapper.tracking.*, mapper.mapping.*.
defaults:
  - override /poses: semslam
ckpt_path: null
task:
  name: semslam
  run:
    _target_: semmap.tasks.semslam.run
    _partial_: true
  scene: null            # the scene to run; null = the data's first scene
  frames: null           # the first N frames of the scene; null = all
  align: none            # ATE alignment: none (the run starts at the first frame's pose, so the frames agree) | se3 | sim3
  figure_frames: 3       # held-out frames shown rendered beside their input
  checkpoint_every: 1    # write DIR/checkpoints/last.ckpt after every n-th mapping (and at the end)
  mesh: true
  progress: true

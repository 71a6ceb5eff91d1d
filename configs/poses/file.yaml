# poses=file poses.path=FILE: a trajectory file, e.g. ORB-SLAM2's CameraTrajectory.txt / KeyFrameTrajectory.txt
name: file
path: null          # required; '{scene}' in it is replaced by each scene's name (quote it for Hydra:
                    # 'poses.path="runs/{scene}.txt"')
format: null        # tum | rows4x4 | kitti | redwood; null = detected from the file
max_dt: 0.02        # seconds: a frame takes the nearest pose within this (TUM files)
align: none         # none | se3 | sim3 (monocular trajectories: unknown scale) onto the frames' ground truth
fps: 30.0           # formats without timestamps: frame index = round(frame timestamp * fps)
source:
  _target_: semmap.tracking.file.TrajectoryFilePoses
  path: ${poses.path}
  format: ${poses.format}
  max_dt: ${poses.max_dt}
  align: ${poses.align}
  fps: ${poses.fps}

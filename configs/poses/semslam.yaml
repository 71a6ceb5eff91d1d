# poses=semslam (evaluate.py task=semslam only): the Sem-SLAM tracker's own poses, tracked against the field
# frame by frame from the first frame's pose: its ground truth, or poses.first when given
defaults:
  - orb@orb   # poses.orb: the ORB front end of mapper.tracking.guess=orb, with poses=orb's settings
              # (poses.orb.n_features=2000, poses.orb.source.ratio=0.8, ...)
  - _self_
name: semslam
first: null         # 4x4 camera-to-world of the first frame, [[...],[...],[...],[...]]; null = the frame's own pose
source:
  _target_: semmap.tracking.field.FieldTrackerPoses
orb:
  anchor: identity  # the guess is ORB's frame-to-frame motion, so it reads no ground truth

# poses=semslam (evaluate.py task=semslam only): the Sem-SLAM tracker's own poses, tracked against the field
# frame by frame from the first frame's pose: its ground truth, or poses.first when given
name: semslam
first: null         # 4x4 camera-to-world of the first frame, [[...],[...],[...],[...]]; null = the frame's own pose
source:
  _target_: semmap.tracking.field.FieldTrackerPoses

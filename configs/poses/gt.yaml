# poses=gt: the dataset's own camera-to-world poses (frames without one get none)
name: gt
source:
  _target_: semmap.tracking.gt.GroundTruthPoses

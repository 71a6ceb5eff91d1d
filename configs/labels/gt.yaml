# labels=gt: the ground truth as one-hot probabilities (an oracle that isolates the map builder)
name: gt
source:
  _target_: semmap.labels.ground_truth.GroundTruthLabels
  num_classes: ${classes.num_classes}

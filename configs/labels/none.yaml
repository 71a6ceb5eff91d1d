# labels=none: no semantic input (data without labels, e.g. 7-Scenes): the Sem-SLAM semantic and feature terms
# are off and no semantic figure is reported
name: none
source:
  _target_: semmap.labels.none.NoLabels
  num_classes: ${classes.num_classes}

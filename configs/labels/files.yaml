# labels=files labels.path=DIR: precomputed predictions at the prediction grid, one file per frame:
# DIR/<scene>/<frame_id>.npy (or DIR/<frame_id>.npy) with probabilities (21,H,W), or .png class ids (0 = none)
name: files
path: null
source:
  _target_: semmap.labels.files.FileLabels
  path: ${labels.path}
  num_classes: ${classes.num_classes}

# TUM RGB-D: <root>/<sequence>/{rgb.txt, depth.txt, groundtruth.txt}; no labels.
name: tum
root: ???
scenes: null
every_n: 1
image_size: null
max_dt: 0.02          # seconds, colour-depth association
max_dt_groundtruth: 0.02
intrinsics: null      # [fx, fy, cx, cy]; null = by sequence name (freiburg1/2/3)
max_depth: 10.0
dataset:
  _target_: semmap.data.tum.TUMDataset
  root: ${data.root}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  max_dt: ${data.max_dt}
  max_dt_groundtruth: ${data.max_dt_groundtruth}
  intrinsics: ${data.intrinsics}

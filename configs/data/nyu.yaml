# NYU Depth v2 labelled frames as flat files: <id>.png, depth_gt_<id>.png, segm_gt_<id>.png (40 classes)
name: nyu
root: ???
scenes: null
every_n: 1
image_size: null
label_offset: 1       # stored value + offset = nyu40 id
max_depth: 10.0
dataset:
  _target_: semmap.data.nyu.NYUDataset
  root: ${data.root}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  label_offset: ${data.label_offset}
  classes: ${classes.name}   # classes=nyu40: the 40 NYU classes natively; scannet20 (the default): mapped to 20

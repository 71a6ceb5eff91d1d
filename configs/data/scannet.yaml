# ScanNet's exported layout: <root>/<scene>/{color,depth,pose,intrinsic,label-filt}/
name: scannet
root: ???
scenes: null          # list of scene folder names; null = every scene under root (or split_file)
split_file: null      # e.g. scannetv2_val.txt: one scene name per line
every_n: 1
image_size: null
label_map: ${data.root}/scannetv2-labels.combined.tsv
max_depth: 10.0
dataset:
  _target_: semmap.data.scannet.ScanNetDataset
  root: ${data.root}
  scenes: ${data.scenes}
  split_file: ${data.split_file}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  label_map: ${data.label_map}
  classes: ${classes.name}   # scannet20 (the default) or nyu40 (ScanNet's nyu40id column itself)

# Replica as NICE-SLAM (<scene>/results/, traj.txt) or Semantic-NeRF (<scene>/rgb/, depth/, traj_w_c.txt) export it.
name: replica
root: ???
scenes: null
every_n: 1
image_size: null
camera: null          # {w, h, fx, fy, cx, cy, scale}; null = cam_params.json or NICE-SLAM's camera
label_map: null       # 'raw_id,class_id' CSV for semantic_class images
max_depth: 10.0
dataset:
  _target_: semmap.data.replica.ReplicaDataset
  root: ${data.root}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  camera: ${data.camera}
  label_map: ${data.label_map}
  classes: ${classes.name}          # the label map's class ids are of this set (classes=...)
  num_classes: ${classes.num_classes}

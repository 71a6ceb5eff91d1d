# Redwood: color/, depth/ (mm), trajectory.log
name: redwood
root: ???
scenes: null
every_n: 1
image_size: null
trajectory: trajectory.log
intrinsics: null      # [fx, fy, cx, cy]; null = camera_file or the PrimeSense default
camera_file: null     # Open3D camera JSON
max_depth: 10.0
dataset:
  _target_: semmap.data.frames.RedwoodDataset
  root: ${data.root}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  trajectory: ${data.trajectory}
  intrinsics: ${data.intrinsics}
  camera_file: ${data.camera_file}

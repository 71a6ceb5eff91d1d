# 7-Scenes / 3DMatch: frame-NNNNNN.{color.jpg|png, depth.png, pose.txt} + camera-intrinsics.txt
name: frames
root: ???
scenes: null
every_n: 1
image_size: null
intrinsics: null      # [fx, fy, cx, cy]; null = camera-intrinsics.txt
max_depth: 10.0
dataset:
  _target_: semmap.data.frames.FramesDataset
  root: ${data.root}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  intrinsics: ${data.intrinsics}

# The embedded default: procedural furnished rooms, rendered on first use into a cache folder
# ($SEMMAP_CACHE or ~/.cache/semmap), in ScanNet's exported layout and read back by the ScanNet loader.
name: synthetic
root: null          # cache folder; null = default
num_scenes: 25      # five rooms of each of the five kinds; every run of five (0-4, 5-9, ...) is one of each
split_group: 5      # train.py's default split takes whole runs: train 0-14, val 15-19, test 20-24 (every kind in each)
frames_per_scene: 36
seed: 0
step: 0.03          # metres the camera moves per frame
scenes: null        # subset of scene folder names; null = all
every_n: 1
image_size: null    # [H, W]; null = the depth camera's 480x640
max_depth: 10.0     # metres; depth is normalised to [-1, 1] over [0, max_depth]
dataset:
  _target_: semmap.data.synthetic.SyntheticScenes
  root: ${data.root}
  num_scenes: ${data.num_scenes}
  frames_per_scene: ${data.frames_per_scene}
  seed: ${data.seed}
  step: ${data.step}
  scenes: ${data.scenes}
  every_n: ${data.every_n}
  image_size: ${data.image_size}
  classes: ${classes.name}   # scannet20 (the default) or nyu40 (ScanNet's nyu40id column itself)

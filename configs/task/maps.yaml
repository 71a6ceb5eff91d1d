# @package _global_
# python evaluate.py task=maps data=... poses=gt|file|orb labels=gt|gt_noisy|files|segmenter \
#     map.methods=[single_view,multi_view,bayes,max] map.resolutions=[0.02,0.04,0.08] output_dir=DIR
# Writes DIR/report.json (methods: single_view, multi_view, bayes_<res>, max_<res>), report.md, report.html,
# figures, and the maps under DIR/maps/ (<method>.ply, bayes_<res>.bt, bayes_<res>.npz, ...).
ckpt_path: ${oc.select:map.tuned.ckpt_path,null}  # labels=segmenter (map=tuned: the tuner's choice)
task:
  name: maps
  run:
    _target_: semmap.tasks.maps.run
    _partial_: true
  scenes: null              # scene names to map; null = every scene of the dataset (or of task.split)
  split: null               # train | val | test: the segmenter checkpoint's scenes of that split (labels=segmenter)
  inference_eval_frames: 10 # 2D evaluation on at most this many inference frames per scene (evenly spaced)
  heldout_frames: 10        # ... and on at most this many frames the maps were not built from
  gt_voxel: 0.02            # 3D: ground-truth cloud from GT labels and poses, one point per voxel of this size
  gt_every: 2               # ... built from every n-th frame of the scene
  match_radius: 0.04        # ... each point takes the nearest map element within max(this, map resolution)
  point_voxel: 0.01         # point maps are thinned to one point per voxel of this size for the 3D match
  export: true              # write the maps under DIR/maps/
  figures: true
  threads: null             # torch threads; null = torch's default
  progress: true

# @package _global_
# python evaluate.py task=predict ckpt_path=CKPT data=<dataset> output_dir=DIR [crf.iterations=I] [task.probs=true]
# The segmenter (refined by the dense CRF when crf.iterations > 0) over every frame: DIR/<scene>/<frame_id>.png class
# ids (and .npy probabilities with task.probs=true) in the layout labels=files reads, DIR/overlays/ colour overlays,
# DIR/predict.json (what made them) and DIR/report.json. Rerun into the same DIR to resume: frames already written
# are skipped. Predictions are on the grid of map.crop / map.rescale, as task=maps asks its label source.
defaults:
  - override /labels: segmenter
ckpt_path: null
task:
  name: predict
  run:
    _target_: semmap.tasks.predict.run
    _partial_: true
  scenes: null      # scene names; null = every scene of the dataset (or of task.split)
  split: null       # train | val | test: the checkpoint's scenes of that split
  probs: false      # also write the probabilities (C,H,W) float32 as .npy (labels=files then reads those)
  overlays: true    # DIR/overlays/<scene>/<frame_id>.jpg: the frame blended with the predicted class colours
  threads: null     # torch threads; null = torch's default
  progress: true

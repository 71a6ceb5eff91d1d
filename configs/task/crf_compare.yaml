# @package _global_
# python evaluate.py task=crf_compare ckpt_path=CKPT data=<dataset> output_dir=DIR
# Both CRF backends (pydensecrf, fast) at the crf.* parameters, at each of task.iterations, on the same frames:
# report.json with agreement (per I), ms (per backend and I), acc_gain (per backend and I, over I = 0).
ckpt_path: null
task:
  name: crf_compare
  run:
    _target_: semmap.tasks.crf_compare.run
    _partial_: true
  split: null                       # the checkpoint's train | val | test scenes, or null for every frame
  frames: 6                         # frames compared, evenly spaced
  iterations: [0, 1, 2, 3, 4, 5]   # I = 0 (no CRF) is always added: acc_gain is measured against it

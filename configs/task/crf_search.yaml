# @package _global_
# python evaluate.py task=crf_search ckpt_path=CKPT data=<dataset> output_dir=DIR crf.search.samples=50
# Random search of the CRF kernel parameters (at crf.iterations, with crf.backend) for the best post-CRF mean
# class accuracy on the checkpoint's validation frames, crf.search.per_scene per scene. The current crf values
# are trial 0. Writes DIR/crf/<crf.search.name>.yaml; load it with
#   python evaluate.py ... 'hydra.searchpath=[file:///abs/path/to/DIR]' crf=<crf.search.name>
# or set crf.search.save_to=configs/crf/<name>.yaml to be able to say crf=<name> directly.
ckpt_path: null
task:
  name: crf_search
  run:
    _target_: semmap.tasks.crf_search.run
    _partial_: true
  split: val            # the checkpoint's split searched on: train | val | test | null (every frame)
crf:
  search:
    samples: 50         # random parameter sets tried (after the current ones)
    per_scene: 2        # frames per scene, evenly spaced
    max_frames: null    # at most this many frames in all (null = no limit)
    seed: 0
    name: searched      # DIR/crf/<name>.yaml
    save_to: null       # also write the parameter file here
    ranges:             # each sampled log-uniformly in [low, high]
      gaussian_sxy: [1.0, 8.0]
      gaussian_compat: [0.5, 8.0]
      bilateral_sxy: [20.0, 160.0]
      bilateral_srgb: [3.0, 30.0]
      bilateral_compat: [1.0, 15.0]

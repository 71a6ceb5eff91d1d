# @package _global_
# python evaluate.py task=tune tune.ckpt_w05=CKPT tune.ckpt_w1=CKPT data=... output_dir=DIR
# The first paper's real-time tuning (its section 5): an accuracy model per (w, I) from settings scored on random
# frames, a density model r^2 c^2 / s checked against the single-view map's point counts, network and CRF timing
# models fitted on this machine, the real-time filter and the Pareto front of accuracy against density; a few
# front settings run through the real pipeline as validation. Writes DIR/pareto.json, DIR/report.json (.md,
# .html), DIR/samples.json (the measured samples: task=tune tune.merge=[DIR] re-fits from them) and figures.
# Shards: python evaluate.py -m task=tune hydra/launcher=joblib hydra.launcher.n_jobs=2 \
#           tune.shard=0/4,1/4,2/4,3/4 tune.ckpt_w05=... tune.ckpt_w1=... output_dir=DIR   (DIR/0 .. DIR/3)
#         python evaluate.py task=tune tune.merge=[DIR/0,DIR/1,DIR/2,DIR/3] tune.ckpt_w05=... tune.ckpt_w1=... output_dir=OUT
ckpt_path: null
task:
  name: tune
  run:
    _target_: semmap.tasks.tune.run
    _partial_: true
  scenes: null          # scene names to tune on; null = the checkpoints' task.split scenes
  split: val            # train | val | test (as the checkpoint records its splits) | null = every scene
  figures: true
  threads: null         # torch threads; null = torch's default (timings are of this machine as it is set)
  progress: true
tune:
  ckpt_w05: null        # a MobileNet of width 0.5 (train.py experiment=mobilenet_rgbd_w05); null = not tuned
  ckpt_w1: null         # a MobileNet of width 1.0 (experiment=mobilenet_rgbd_w1); null = not tuned
  accuracy_samples: 96  # settings scored for the accuracy model (the paper: 3500); (w, I) in turn, r and c at random
  frames_per_sample: 8  # random frames each is scored on (the paper: 32)
  timing_samples: 40    # settings timed for the timing models (the paper: 170); every 4th is held out
  timing_frames: 3      # new frames per timing sample; the median is kept
  density_samples: 6    # (r, c, s) settings whose single-view map point counts check the density model
  density_max_skip: 3   # ... with s in 1..this (the model counts K/s inference frames; a scene has ceil(K/s))
  candidates: 2000      # settings drawn from the joint space for the front
  max_skip: 5           # s in 1..max_skip among the candidates
  keyframe_ms: 1040     # the keyframe interval (ms; the paper's ScanNet figure), or auto: poses=orb's on these scenes
  objective: overall    # overall | per_class: the accuracy on the front's axis
  accuracy_model: auto  # mean (the paper's: per (w, I)) | additive (+ linear in r and c) | auto (additive if F-test p < 0.05)
  choose: accuracy_se   # the setting write_config writes: accuracy_se (the densest front setting within one standard
                        # error of the most accurate) | accuracy (the most accurate) | density (the densest)
  min_density: 0.0      # ... among front settings at least this dense (r^2 c^2 / s)
  validate: 3           # front settings run through the real pipeline (whole scene) beside their predictions
  validation_scene: null  # the scene they run on; null = the first tuning scene
  eval_frames: null     # ... scored in at most this many of its inference views (null = all of them)
  write_config: null    # e.g. configs/map/tuned.yaml: the chosen setting, for evaluate.py task=maps map=tuned
  shard: null           # i/n: measure only accuracy samples i, i+n, ... and write DIR/samples.json
  merge: null           # [DIR, ...]: fit on the union of these runs' accuracy samples (timing measured here)
  seed: 0

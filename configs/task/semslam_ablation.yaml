# @package _global_
# python evaluate.py task=semslam_ablation data=... [labels=segmenter labels.ckpt_path=CKPT labels.features=true]
#     [task.tables=[losses,noise,weights,fusion]] [task.rows=N] [task.seeds=[0,1,2]] output_dir=DIR
# The Sem-SLAM paper's ablations on one scene, each row a whole online run (task=semslam's loop and settings):
# losses (its Table 4), label noise (Table 5; the ground truth corrupted as labels=gt_noisy, Gaussian levels are
# standard deviations), loss-weight presets (Table 6) and the fusion variants. DIR/report.json holds `rows`.
defaults:
  - override /poses: semslam
ckpt_path: null
task:
  name: semslam_ablation
  run:
    _target_: semmap.tasks.semslam_ablation.run
    _partial_: true
  scene: null
  frames: null           # the first N frames of the scene; null = all
  tables: [losses, noise, weights, fusion]
  rows: null             # the first N rows of each table; null = all
  seeds: null            # e.g. [0,1,2]: each row runs once per seed (the run task=semslam seed=N makes) and shows the
                         # means with their ranges; null = one run at `seed`
  align: none
  progress: true

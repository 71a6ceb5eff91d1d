# @package _global_
# The Sem-SLAM field fitted with known poses (third paper, section 3):
#   python train.py experiment=semslam [data=...] [poses=gt|file|orb] [labels=gt|gt_noisy|files|segmenter
#   labels.ckpt_path=CKPT] [mapper/weights=...] [mapper.fusion=concat|cross|cross_self] output_dir=DIR
# Resume with ckpt_path=DIR/checkpoints/last.ckpt. One scene: task.scene (default: the data's first scene).
defaults:
  - /labels: gt
  - /poses: gt
  - /crf: default
  - /mapper: default
  - override /model: null
  - override /optimizer: null
  - override /scheduler: null
  - _self_

task:
  name: semslam_fit
  run:
    _target_: semmap.tasks.semslam_fit.run
    _partial_: true
  scene: null
  progress: true
labels:
  ckpt_path: null        # labels=segmenter: the segmenter checkpoint (ckpt_path= resumes the field here)
  features: true         # labels=segmenter: its penultimate-layer features feed the feature loss
datamodule: null
module: null
device: cpu
trainer:
  max_steps: 1200        # ours: mapping iterations on the CPU (SNI-SLAM: 1000 on the first frame, 15 per keyframe)
  val_check_interval: 600
  check_val_every_n_epoch: null
  num_sanity_val_steps: 0
  log_every_n_steps: 10
callbacks:
  checkpoint: null
  final_validation: null
  last:
    monitor: null
  lr_monitor: null

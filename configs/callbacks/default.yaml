# Lightning callbacks of train.py (name: node; callbacks.NAME=null drops one). The train task points every
# checkpoint callback's dirpath at the run folder's checkpoints/.
checkpoint:            # best by validation mean per-class accuracy (the paper's criterion)
  _target_: lightning.pytorch.callbacks.ModelCheckpoint
  dirpath: ${output_dir}/checkpoints   # the train task points every checkpoint callback at the run folder
  filename: best-step{step}
  auto_insert_metric_name: false
  monitor: val/mean_class_acc
  mode: max
  save_top_k: 1
last:                  # last.ckpt, rewritten every trainer.val_check_interval steps and at the end: resume with ckpt_path=
  _target_: semmap.lit.callbacks.LastModelCheckpoint
  dirpath: ${output_dir}/checkpoints
  filename: last
  monitor: null
  save_top_k: 1
  every_n_train_steps: ${trainer.val_check_interval}
  enable_version_counter: false
final_validation:      # validate the weights of the last step too (max_steps not a multiple of val_check_interval)
  _target_: semmap.lit.callbacks.ValidateFinalStep
lr_monitor:
  _target_: lightning.pytorch.callbacks.LearningRateMonitor
  logging_interval: step

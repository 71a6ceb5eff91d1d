# TensorBoard: tensorboard --logdir DIR/tensorboard
_target_: lightning.pytorch.loggers.TensorBoardLogger
save_dir: ${output_dir}   # the train task points this at the run folder
name: tensorboard
version: ""
default_hp_metric: false

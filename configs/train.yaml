# python train.py [experiment=mobilenet_rgbd_w05] [data=...] [key=value ...] output_dir=DIR
# Trains a segmenter with Lightning; writes DIR/checkpoints/{last,best-*}.ckpt, DIR/tensorboard/, DIR/report.json.
# Resume exactly (same step, optimizer and scheduler state): ckpt_path=last output_dir=DIR (or ckpt_path=DIR/checkpoints/last.ckpt)
defaults:
  - _self_
  - data: synthetic
  - classes: scannet20    # scannet20 | nyu40 | ade20k | file (classes.path=FILE.tsv)
  - model: mobilenet_rgbd_w05
  - optimizer: adam
  - scheduler: poly
  - trainer: cpu
  - logger: tensorboard    # tensorboard | csv | many (both) | null
  - callbacks: default     # checkpoints (best, last), final-step validation, learning-rate monitor
  - experiment: null
  - hparams_search: null
  - debug: null            # fdr (one batch of each stage) | overfit (memorise two batches) | profiler

num_classes: ${classes.num_classes}  # of the class set (0 = unlabelled included); interpolated below
output_dir: outputs/train/${now:%Y-%m-%d}/${now:%H-%M-%S}
seed: 0
optimized_metric: null   # what train.py returns to a Hydra sweeper (hparams_search=optuna: val/mean_class_acc)
extras:
  print_config: false    # print the resolved config as a tree at start
ckpt_path: null          # a last.ckpt to resume from; last = output_dir's checkpoints/last.ckpt (the run goes on there)

task:
  name: train
  run:
    _target_: semmap.tasks.train.run
    _partial_: true
  test: true             # evaluate the best checkpoint on the test split at the end

datamodule:
  _target_: semmap.data.datamodule.RGBDDataModule
  dataset: ${data.dataset}
  max_depth: ${data.max_depth}
  splits: null           # {train: [...], val: [...], test: [...]} scene names or split files
  val_fraction: 0.2
  test_fraction: 0.2
  batch_size: 8
  eval_batch_size: 1
  num_workers: 1
  crop_size: [224, 224]
  scale_area: [0.25, 1.0]  # random rescale by area, then a random crop (the paper's augmentation)
  flip: true
  class_focus: 0.0       # probability that a crop is placed around a pixel of a class drawn uniformly among its frame's
  augment: true          # false: whole training frames, no rescale, crop or flip
  train_samples_per_epoch: null
  cache_frames: true     # decoded training frames kept in memory: only the first epoch reads and decodes images
  split_group: ${oc.select:data.split_group,1}  # val/test take whole runs of this many scenes (synthetic: 5)
  eval_every_n: 1        # validation and test during training read every n-th frame of their scenes
  num_classes: ${num_classes}  # class ids 0..num_classes-1 counted for the class weights

module:                  # built by the train task with the net, optimizer and scheduler above
  _target_: semmap.lit.segmentation.SegmentationModule
  _partial_: true
  num_classes: ${num_classes}
  classes: ${classes.name}      # the class set the checkpoint records
  classes_path: ${classes.path}
  max_depth: ${data.max_depth}
  image_size: ${data.image_size}
  aux_weight: 0.4        # weight of the auxiliary head's loss (models with aux: true)
  scheduler_interval: step
  class_weighting: true  # per-class loss weights from class frequency in the training split:
  class_weight_power: 1.0  # weight = frequency ** -power (1 = inverse frequency, 0.5 = its square root)
  log_images: 4          # validation frames shown as TensorBoard panels
  channels_last: true    # NHWC memory format (faster convolutions)

hydra:
  callbacks:
    settings:        # every setting checked (src/semmap/tasks/settings.py) before anything is written
      _target_: semmap.tasks.runner.CheckSettings
  run:
    dir: ${output_dir}
  sweep:
    dir: ${output_dir}
    subdir: ${hydra.job.num}
  job:
    chdir: false

# python evaluate.py task=<task> data=<dataset> output_dir=DIR [key=value ...]
defaults:
  - data: synthetic
  - poses: gt          # gt | file (poses.path=...) | orb | semslam (task=semslam: tracked against the field)
  - classes: scannet20 # the data's class set: scannet20 | nyu40 | ade20k | file (classes.path=FILE.tsv)
  - crf: default       # dense CRF refinement: crf.backend=fast|pydensecrf crf.iterations=0..5
  - labels: gt         # label source: gt | gt_noisy | files (labels.path=...) | segmenter (ckpt_path=...) | none
  - map: default       # task=maps map builders: map.methods, map.resolutions, r / c / s
  - mapper: default    # the Sem-SLAM field (neural mapper): sizes, samples, loss weights (mapper/weights=...)
  - task: inspect
  - _self_

output_dir: outputs/${task.name}/${now:%Y-%m-%d}/${now:%H-%M-%S}  # by task, as train.py writes outputs/train/...
seed: 0
extras:
  print_config: false  # print the resolved config as a tree at start
device: cpu  # or cuda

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

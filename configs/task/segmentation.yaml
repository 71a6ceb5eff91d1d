# @package _global_
# python evaluate.py task=segmentation ckpt_path=CKPT data=<dataset> output_dir=DIR
# Writes report.json (overall_acc, mean_class_acc, miou, class_acc / class_iou by class name, frames,
# ms_per_frame, params, model_mb), report.md, report.html and examples.png; with the CRF (task.refine) also
# pre_crf / post_crf blocks, the pre/post table in the shape of the paper's Table 1 and crf_examples.png.
ckpt_path: null
task:
  name: segmentation
  run:
    _target_: semmap.tasks.segmentation.run
    _partial_: true
  split: null        # train | val | test: that split of the checkpoint's training scenes; null = every frame
  examples: 4        # frames shown in examples.png
  threads: null      # torch threads for inference; null = torch's default
  refine: ${crf.refiner}  # refine(probs (21,H,W), rgb uint8 (H,W,3)) -> probs: the dense CRF of the crf group
                          # (crf.backend, crf.iterations; adds pre_crf/post_crf); null = no refinement

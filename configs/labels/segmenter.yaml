# labels=segmenter ckpt_path=CKPT crf.iterations=I: the trained network (its width w is the checkpoint's),
# softmax probabilities at the prediction grid, refined by the dense CRF (crf.backend) when I > 0
name: segmenter
source:
  _target_: semmap.tasks.map_labels.SegmenterLabels
  ckpt_path: ${oc.select:ckpt_path,null}   # the top-level ckpt_path (task=maps declares it)
  refine: ${crf.refiner}
  iterations: ${crf.iterations}
  device: ${device}

# labels=segmenter ckpt_path=CKPT crf.iterations=I: the trained network (its width w is the checkpoint's),
# softmax probabilities at the prediction grid, refined by the dense CRF (crf.backend) when I > 0;
# labels.features=true also returns the network's penultimate-layer features (the neural mapper reads them)
name: segmenter
features: false
ckpt_path: ${oc.select:ckpt_path,null}   # the segmenter; by default the top-level ckpt_path (evaluate.py's tasks)
source:
  _target_: semmap.labels.segmenter.SegmenterLabels
  ckpt_path: ${labels.ckpt_path}
  refine: ${crf.refiner}
  iterations: ${crf.iterations}
  device: ${device}
  features: ${labels.features}
  classes: ${classes.name}            # the data's class set: the checkpoint's is mapped to it (nyu40 -> scannet20)
  classes_path: ${oc.select:classes.path,null}

# @package _global_
# python evaluate.py task=export_onnx ckpt_path=CKPT [data=<real frames>] output_dir=DIR
# Writes DIR/model.onnx (input rgbd (B,4,H,W) normalised, output logits (B,K,H,W), K the class ids of the checkpoint's class set; batch, height and width
# dynamic) and DIR/report.json with onnx_max_abs_diff and onnx_argmax_agreement against PyTorch.
ckpt_path: null
task:
  name: export_onnx
  run:
    _target_: semmap.tasks.export_onnx.run
    _partial_: true
  opset: 17
  trace_size: [240, 320]     # [H, W] of the example input used for tracing (any size runs afterwards)
  random_shapes: [[1, 480, 640], [2, 240, 320], [1, 131, 97]]   # [B, H, W] of fresh random inputs
  frames: 4                  # real frames of data= checked too (0 = none)
  threads: 2                 # onnxruntime intra-op threads and torch threads
  reference: float64         # PyTorch reference precision: float64 = the network's exact value, so the figures
                             # measure the export's own error; float32 differences are reported beside them
  max_abs_diff: 1.0e-4
  min_argmax_agreement: 0.999

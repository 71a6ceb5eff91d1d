"""ONNX export of a network and its parity check against onnxruntime."""

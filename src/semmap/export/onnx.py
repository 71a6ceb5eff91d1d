"""Export a module to ONNX with dynamic batch / height / width and compare it with onnxruntime."""

from __future__ import annotations

import warnings
from pathlib import Path

import numpy as np
import torch
from torch import Tensor, nn

from semmap.utils.io import atomic_path

INPUT, OUTPUT = "rgbd", "logits"
DYNAMIC = {0: "batch", 2: "height", 3: "width"}


def export_onnx(module: nn.Module, path: str | Path, example: Tensor, opset: int = 17) -> Path:
    """Trace module(example) into an ONNX file (atomically); input 'rgbd', output 'logits', dims 0, 2, 3 dynamic.

    Uses the TorchScript-based exporter (it needs no extra packages); the graph is checked with onnx.checker.
    """
    import onnx

    module = module.eval()
    with atomic_path(path) as tmp, warnings.catch_warnings():
        warnings.simplefilter("ignore")
        torch.onnx.export(module, (example,), str(tmp), dynamo=False, input_names=[INPUT], output_names=[OUTPUT],
                          dynamic_axes={INPUT: DYNAMIC, OUTPUT: DYNAMIC}, opset_version=opset,
                          do_constant_folding=True)
        onnx.checker.check_model(str(tmp))
    return Path(path)


def ort_session(path: str | Path, threads: int = 2, denormal_as_zero: bool = False):
    """An onnxruntime CPU session with `threads` intra-op threads and full graph optimisation.

    denormal_as_zero flushes denormal floats (as torch.set_flush_denormal(True) does for eager PyTorch).
    """
    import onnxruntime as ort

    options = ort.SessionOptions()
    if denormal_as_zero:
        options.add_session_config_entry("session.set_denormal_as_zero", "1")
    options.intra_op_num_threads = int(threads)
    options.inter_op_num_threads = 1
    options.graph_optimization_level = ort.GraphOptimizationLevel.ORT_ENABLE_ALL
    return ort.InferenceSession(str(path), options, providers=["CPUExecutionProvider"])


def dynamic_dims(path: str | Path) -> dict[str, list]:
    """{input/output name: dims}, a dim being its symbolic name (dynamic) or its size (fixed)."""
    import onnx

    model = onnx.load(str(path), load_external_data=False)
    dims = {}
    for value in list(model.graph.input) + list(model.graph.output):
        dims[value.name] = [d.dim_param or d.dim_value for d in value.type.tensor_type.shape.dim]
    return dims


def compare(module: nn.Module, session, inputs: list[Tensor]) -> dict:
    """PyTorch vs onnxruntime on each (B,C,H,W) input: max |logit difference| and argmax agreement.

    Returns {'max_abs_diff', 'argmax_agreement' (pooled over all pixels), 'per_input': [...]}.
    """
    per_input, agree, total, worst = [], 0, 0, 0.0
    module = module.eval()
    for x in inputs:
        with torch.no_grad():
            ref = module(x).numpy()
        out = session.run([OUTPUT], {INPUT: x.numpy().astype(np.float32)})[0]
        if out.shape != ref.shape:
            raise AssertionError(f"onnxruntime gave {out.shape}, PyTorch {ref.shape}")
        diff = float(np.abs(out - ref).max())
        same = int((out.argmax(axis=1) == ref.argmax(axis=1)).sum())
        pixels = ref.shape[0] * ref.shape[2] * ref.shape[3]
        per_input.append({"shape": list(x.shape), "max_abs_diff": diff, "argmax_agreement": same / pixels,
                          "max_abs_logit": float(np.abs(ref[:, 1:]).max())})
        agree, total, worst = agree + same, total + pixels, max(worst, diff)
    return {"max_abs_diff": worst, "argmax_agreement": agree / total if total else float("nan"),
            "per_input": per_input}

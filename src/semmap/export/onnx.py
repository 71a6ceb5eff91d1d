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


def _agreement(a: np.ndarray, b: np.ndarray) -> int:
    return int((a.argmax(axis=1) == b.argmax(axis=1)).sum())


def _max_abs_diff(a: np.ndarray, b: np.ndarray) -> float:
    """max |a - b|, NaN when either holds NaN or inf anywhere (NaN never compares, so it must not vanish)."""
    if not (np.isfinite(a).all() and np.isfinite(b).all()):
        return float("nan")
    return float(np.abs(a - b).max())


def _worst(a: float, b: float) -> float:
    """The larger of two differences, NaN if either is (Python's max drops NaN depending on the order)."""
    return float("nan") if np.isnan(a) or np.isnan(b) else max(a, b)


def compare(module: nn.Module, session, inputs: list[Tensor], float64: bool = False) -> dict:
    """PyTorch vs onnxruntime on each (B,C,H,W) input: max |logit difference| and argmax agreement.

    With float64, the reference is the same module evaluated in float64 (the network's exact value, so the
    figures measure the export's own float32 error rather than the sum of two float32 round-offs), and the
    float32 comparison is reported beside it. Returns {'max_abs_diff', 'argmax_agreement' (pooled over all
    pixels), 'reference', 'float32': {...}, 'torch_float32_vs_float64' (with float64), 'non_finite':
    {'pytorch', 'onnxruntime'} (counts of NaN/inf float32 logits), 'per_input': [...]}. Any NaN or inf logit makes
    the differences NaN (never a max of 0 from comparisons that are all false): a failure, not a pass.
    """
    import copy

    module = module.eval()
    exact = copy.deepcopy(module).double() if float64 else None
    per_input, stats = [], {"agree": 0, "agree32": 0, "pixels": 0, "diff": 0.0, "diff32": 0.0, "noise": 0.0,
                            "bad_torch": 0, "bad_ort": 0}
    for x in inputs:
        with torch.no_grad():
            ref32 = module(x).numpy()
            ref = exact(x.double()).numpy() if exact is not None else ref32
        out = session.run([OUTPUT], {INPUT: x.numpy().astype(np.float32)})[0]
        if out.shape != ref32.shape:
            raise AssertionError(f"onnxruntime gave {out.shape}, PyTorch {ref32.shape}")
        row = {"shape": list(x.shape), "max_abs_diff": _max_abs_diff(out, ref),
               "argmax_agreement": _agreement(out, ref) / (ref.shape[0] * ref.shape[2] * ref.shape[3]),
               "float32_max_abs_diff": _max_abs_diff(out, ref32),
               "max_abs_logit": float(np.abs(ref32[:, 1:]).max()),
               "non_finite": {"pytorch": int((~np.isfinite(ref32)).sum()),
                              "onnxruntime": int((~np.isfinite(out)).sum())}}
        stats["bad_torch"] += row["non_finite"]["pytorch"]
        stats["bad_ort"] += row["non_finite"]["onnxruntime"]
        stats["agree"] += _agreement(out, ref)
        stats["agree32"] += _agreement(out, ref32)
        stats["pixels"] += ref.shape[0] * ref.shape[2] * ref.shape[3]
        stats["diff"] = _worst(stats["diff"], row["max_abs_diff"])
        stats["diff32"] = _worst(stats["diff32"], row["float32_max_abs_diff"])
        if exact is not None:
            row["torch_float32_vs_float64"] = _max_abs_diff(ref32, ref)
            stats["noise"] = _worst(stats["noise"], row["torch_float32_vs_float64"])
        per_input.append(row)
    pixels = stats["pixels"] or 1
    result = {"max_abs_diff": stats["diff"], "argmax_agreement": stats["agree"] / pixels,
              "reference": "pytorch float64" if exact is not None else "pytorch float32",
              "float32": {"max_abs_diff": stats["diff32"], "argmax_agreement": stats["agree32"] / pixels}}
    if exact is not None:
        result["torch_float32_vs_float64"] = stats["noise"]
    result["non_finite"] = {"pytorch": stats["bad_torch"], "onnxruntime": stats["bad_ort"]}
    result["per_input"] = per_input
    return result

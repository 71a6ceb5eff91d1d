"""task=export_onnx: checkpoint -> DIR/model.onnx, checked against PyTorch with onnxruntime -> DIR/report.json."""

from __future__ import annotations

import logging
import math
import sys
from pathlib import Path

import torch
from hydra.utils import instantiate
from omegaconf import DictConfig

from semmap.data.transforms import normalize_rgbd
from semmap.errors import ConfigError, DataError
from semmap.export.onnx import compare, dynamic_dims, export_onnx, ort_session
from semmap.models.checkpoint import checkpoint_classes, load_segmenter
from semmap.models.inference import Predictor, check_input
from semmap.utils.io import atomic_path, write_json_atomic

log = logging.getLogger(__name__)


def random_inputs(shapes, channels: int = 4, seed: int = 0) -> list[torch.Tensor]:
    """Fresh uniform [-1,1] inputs of the given [B,H,W] shapes."""
    g = torch.Generator().manual_seed(seed)
    return [torch.rand(int(b), channels, int(h), int(w), generator=g) * 2 - 1 for b, h, w in shapes]


def frame_inputs(dataset, count: int, max_depth: float) -> tuple[list[torch.Tensor], list[str]]:
    """`count` evenly spaced real frames, normalised as the network saw them in training."""
    n = len(dataset)
    if n == 0:
        raise ConfigError("the dataset holds no frames to check the export on")
    indices = sorted({round(i * (n - 1) / max(count - 1, 1)) for i in range(min(count, n))})
    inputs, names = [], []
    for i in indices:
        frame = dataset[i]
        if not bool(torch.isfinite(frame.depth).all()):
            raise DataError(str(dataset.records[i].files.get("depth", i)), "depth holds non-finite values")
        inputs.append(normalize_rgbd(frame.rgb, frame.depth, max_depth)[None])
        names.append(f"{frame.scene}/{frame.frame_id}")
    return inputs, names


def largest(values) -> float:
    """max of the values, NaN if any is NaN (Python's max keeps or drops a NaN depending on where it stands)."""
    values = [float(v) for v in values]
    return float("nan") if any(math.isnan(v) for v in values) else max(values)


def refuse_non_finite(checks: dict, ckpt_path) -> None:
    """PyTorch logits holding NaN or inf on finite inputs are the checkpoint's failure: DataError naming it."""
    for what, check in checks.items():
        bad = check["non_finite"]["pytorch"]
        if bad:
            raise DataError(str(ckpt_path), f"the network gives NaN/inf logits ({bad} values) on the {what} "
                                            "inputs of the export check, which are finite: its weights overflow")


def run(cfg: DictConfig, output_dir: Path) -> dict:
    if not cfg.get("ckpt_path"):
        raise ConfigError("ckpt_path must be set: python evaluate.py task=export_onnx ckpt_path=CKPT output_dir=DIR")
    if cfg.task.reference not in ("float64", "float32"):
        raise ConfigError(f"task.reference must be float64 or float32, got {cfg.task.reference!r}")
    net, meta = load_segmenter(cfg.ckpt_path)  # NaN/inf weights: DataError(ckpt_path)
    classes = checkpoint_classes(meta)  # one output channel per class of the checkpoint's set
    predictor = Predictor(net).eval()
    h, w = (int(v) for v in cfg.task.trace_size)
    path = output_dir / "model.onnx"
    # model.onnx appears only once its checks ran: a checkpoint or frame that fails them leaves none behind
    with atomic_path(path) as tmp:
        export_onnx(predictor, tmp, torch.zeros(1, 4, h, w), opset=int(cfg.task.opset))
        session = ort_session(tmp, threads=int(cfg.task.threads))
        torch.set_num_threads(int(cfg.task.threads))

        float64 = cfg.task.reference == "float64"
        checks = {"random": compare(predictor, session,
                                    random_inputs(cfg.task.random_shapes, seed=int(cfg.seed or 0)), float64=float64)}
        if int(cfg.task.frames) > 0:
            inputs, names = frame_inputs(instantiate(cfg.data.dataset), int(cfg.task.frames), meta["max_depth"])
            for x in inputs:
                check_input(net, x)
            checks["frames"] = compare(predictor, session, inputs, float64=float64)
            checks["frames"]["frames"] = names
        refuse_non_finite(checks, cfg.ckpt_path)
        dims, file_mb = dynamic_dims(tmp), tmp.stat().st_size / 2 ** 20
    worst = largest(c["max_abs_diff"] for c in checks.values())  # NaN (onnxruntime gave NaN/inf) fails
    agreement = min(c["argmax_agreement"] for c in checks.values())
    passed = bool(worst < float(cfg.task.max_abs_diff) and agreement >= float(cfg.task.min_argmax_agreement))
    report = {"onnx": str(path), "checkpoint": str(cfg.ckpt_path), "arch": meta["arch"],
              "onnx_max_abs_diff": worst, "onnx_argmax_agreement": agreement, "passed": passed,
              "reference": checks["random"]["reference"],
              "float32_max_abs_diff": largest(c["float32"]["max_abs_diff"] for c in checks.values()),
              "float32_argmax_agreement": min(c["float32"]["argmax_agreement"] for c in checks.values()),
              "thresholds": {"max_abs_diff": float(cfg.task.max_abs_diff),
                             "min_argmax_agreement": float(cfg.task.min_argmax_agreement)},
              "dims": dims, "opset": int(cfg.task.opset), "file_mb": file_mb, "classes": classes.name,
              "output_channels": classes.num_classes, "class_names": list(classes.names),
              "data": cfg.data.name, **checks}
    write_json_atomic(output_dir / "report.json", report)
    print(f"{path}: against {report['reference']}: max |logit diff| {worst:.2e}, argmax agreement "
          f"{100 * agreement:.3f}% ({'passed' if passed else 'FAILED'}: < {cfg.task.max_abs_diff:g}, >= "
          f"{100 * float(cfg.task.min_argmax_agreement):g}%); against pytorch float32: "
          f"{report['float32_max_abs_diff']:.2e}, {100 * report['float32_argmax_agreement']:.3f}%")
    if not passed:
        print(f"error: ONNX output differs from PyTorch beyond the thresholds; see {output_dir / 'report.json'}",
              file=sys.stderr)
        sys.exit(1)
    return report

"""labels=segmenter, and the one segmenter inference loop of task=segmentation, crf_search and crf_compare.

segment_frame runs the network on one frame at its own size (normalize_rgbd, predict_logits, softmax), refusing
non-finite logits as the checkpoint's fault; segment runs it over a dataset's frames, refusing non-finite depth as
the frame's; SegmenterLabels is the label source built on segment_frame, optionally refined by the dense CRF.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Callable

import torch
from torch import Tensor, nn
from tqdm import tqdm

from semmap.class_sets import SCANNET20, ClassSet, class_set, mapping
from semmap.data.base import frame_source
from semmap.data.transforms import normalize_rgbd
from semmap.errors import ConfigError, DataError
from semmap.models.checkpoint import checkpoint_classes, checkpoint_of, load_segmenter
from semmap.models.inference import predict_logits, predict_logits_and_features
from semmap.types import LabelPrediction, RGBDFrame

log = logging.getLogger(__name__)


@dataclass
class Segmentation:
    """One frame through the segmenter, on the frame's own grid (H,W).

    probs (C,H,W) float32 softmax on the CPU (class 0 has probability 0); features (F,H,W) float32 on the CPU
    or None (see predict_logits_and_features); ms: milliseconds of the network (CUDA synchronised); index: the
    frame's index in the dataset that `segment` ran over (None from segment_frame).
    """

    frame: RGBDFrame
    probs: Tensor
    features: Tensor | None
    ms: float
    index: int | None = None


def prepare_net(net: nn.Module, device: str | torch.device) -> nn.Module:
    """The net on `device`, in eval mode, with channels-last (NHWC) weights: faster convolutions."""
    return net.to(device).eval().to(memory_format=torch.channels_last)


def segment_frame(net: nn.Module, frame: RGBDFrame, *, max_depth: float, device: str | torch.device = "cpu",
                  features: bool = False) -> Segmentation:
    """The net (on `device`, see prepare_net) on one frame: rgbd = normalize_rgbd(rgb, depth, max_depth), logits
    bilinear to the frame (predict_logits), softmax; the penultimate features too when `features`.

    Logits holding NaN or inf from a finite input (predict_logits refuses a non-finite one) are the network's
    fault: DataError naming its checkpoint (semmap.models.checkpoint.checkpoint_of), never a wrong softmax."""
    rgbd = normalize_rgbd(frame.rgb, frame.depth, max_depth)[None].to(device)
    rgbd = rgbd.contiguous(memory_format=torch.channels_last)
    start = time.perf_counter()
    feats = None
    if features:
        logits, feats = predict_logits_and_features(net, rgbd)
    else:
        logits = predict_logits(net, rgbd)
    if logits.is_cuda:
        torch.cuda.synchronize()
    ms = 1000 * (time.perf_counter() - start)
    if not bool(torch.isfinite(logits).all()):
        where = f"{frame.scene}/{frame.frame_id}"
        raise DataError(checkpoint_of(net), f"the network gives NaN/inf logits on frame {where} (whose input is "
                                            "finite): its weights hold NaN/inf or overflow")
    probs = logits[0].float().softmax(dim=0).cpu()
    return Segmentation(frame, probs, None if feats is None else feats[0].cpu().contiguous(), ms)


def segment(net: nn.Module, dataset, indices: Sequence[int] | None = None, *, max_depth: float,
            device: str | torch.device = "cpu", features: bool = False, progress: bool = False,
            desc: str = "segmenting") -> Iterator[Segmentation]:
    """segment_frame on dataset[i] for each i of `indices` (every frame when None), in order.

    The net is moved to `device` first (prepare_net). A frame whose depth holds NaN or inf is refused with a
    DataError naming its file (frame_source).
    """
    net = prepare_net(net, device)
    # progress: a bar on a terminal only (disable=None), so an error in a log or pipe stays one line
    for i in tqdm(range(len(dataset)) if indices is None else indices, desc=desc, unit="frame",
                  disable=None if progress else True):
        frame = dataset[i]
        if not bool(torch.isfinite(frame.depth).all()):
            raise DataError(frame_source(dataset, i), "depth holds non-finite values (NaN or inf)")
        result = segment_frame(net, frame, max_depth=max_depth, device=device, features=features)
        result.index = i
        yield result


def mapped_probabilities(probs: Tensor, lut: Tensor, num_classes: int) -> Tensor:
    """(C,H,W) probabilities of one class set -> (num_classes,H,W) of another through lut (C,): each class's mass
    goes to the class it maps to; mass mapped to 0 (no counterpart) is dropped and the rest renormalised (a pixel
    whose classes all lack one keeps a uniform vector over 1..num_classes-1)."""
    out = torch.zeros(num_classes, *probs.shape[1:], dtype=probs.dtype).index_add_(0, lut.to(probs.device), probs)
    out[0] = 0
    total = out.sum(0)
    out /= total.clamp_min(1e-12)
    out[1:, total <= 0] = 1.0 / (num_classes - 1)
    return out


class SegmenterLabels:
    """source(frame) -> LabelPrediction(softmax probabilities (C,H,W), all pixels labelled, features) from the
    checkpoint's network at the frame's own size (the prediction grid), then `refine(probs, rgb uint8 (H,W,3))`
    when given (CRF with crf.iterations I; I = 0 leaves the network's output as it is).

    features: also return the network's penultimate-layer features (F,H,W) float32 at the same grid
    (semmap.models.inference.predict_logits_and_features), which the neural mapper reads; else None.
    last_ms: {'net', 'crf'} milliseconds of the last call's network and CRF (0 without one).
    classes (a ClassSet, or its name with classes_path for classes=file): the class set the probabilities are given in, scannet20 by default
    (the maps' set); a checkpoint of another set is mapped when a mapping is known (nyu40 -> scannet20), else refused.
    """

    name = "segmenter"

    def __init__(self, ckpt_path: str | None, refine: Callable | None = None, iterations: int = 0,
                 device: str = "cpu", threads: int | None = None, features: bool = False,
                 classes: str | ClassSet = SCANNET20.name, classes_path: str | None = None):
        self.ckpt_path = ckpt_path
        self.device = torch.device("cuda" if device == "cuda" and torch.cuda.is_available() else "cpu")
        self.refine = refine if int(iterations) > 0 else None
        self.iterations = int(iterations)
        self.features = bool(features)
        self.net, self.meta = None, {}
        self.last_ms = {"net": 0.0, "crf": 0.0}
        if threads:
            torch.set_num_threads(int(threads))
        self.lut = None
        self.classes = classes if isinstance(classes, ClassSet) else class_set(classes, classes_path)
        if ckpt_path:
            net, self.meta = load_segmenter(ckpt_path)
            # a checkpoint of another set than the one asked for needs a known mapping (nyu40 -> scannet20)
            self.lut = mapping(checkpoint_classes(self.meta).name, self.classes.name)
            self.net = prepare_net(net, self.device)
            log.info("segmenter %s (%s), CRF iterations %d", ckpt_path, self.meta.get("arch"), self.iterations)

    def check(self) -> None:
        """Refuse to run without a checkpoint (called before any map is built)."""
        if self.net is None:
            raise ConfigError("labels=segmenter needs ckpt_path=CKPT (a checkpoint written by train.py)")

    @property
    def max_depth(self) -> float:
        return float(self.meta["max_depth"])

    @property
    def width(self):
        """The network's width multiplier w (None for networks without one)."""
        return (self.meta.get("kwargs") or {}).get("width_mult")

    def __call__(self, frame: RGBDFrame) -> LabelPrediction:
        self.check()
        result = segment_frame(self.net, frame, max_depth=self.max_depth, device=self.device, features=self.features)
        probs = result.probs if self.lut is None else mapped_probabilities(result.probs, self.lut,
                                                                                 self.classes.num_classes)
        crf_ms = 0.0
        if self.refine is not None:
            start = time.perf_counter()
            rgb = (frame.rgb.permute(1, 2, 0).clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
            probs = torch.as_tensor(self.refine(probs, rgb), dtype=torch.float32)
            crf_ms = 1000 * (time.perf_counter() - start)
        self.last_ms = {"net": result.ms, "crf": crf_ms}
        return LabelPrediction(probs, torch.ones(frame.height, frame.width, dtype=torch.bool), result.features)


__all__ = ["Segmentation", "SegmenterLabels", "frame_source", "prepare_net", "segment", "segment_frame"]

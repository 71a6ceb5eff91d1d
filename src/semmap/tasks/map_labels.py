"""labels=segmenter: class probabilities from a trained segmenter, optionally refined by the dense CRF."""

from __future__ import annotations

import logging
from typing import Callable

import torch
from torch import Tensor

from semmap.data.transforms import normalize_rgbd
from semmap.errors import ConfigError
from semmap.models.checkpoint import load_segmenter
from semmap.models.inference import predict_logits
from semmap.types import RGBDFrame

log = logging.getLogger(__name__)


class SegmenterLabels:
    """source(frame) -> (softmax probabilities (C,H,W), all pixels labelled), from the checkpoint's network at
    the frame's own size (the prediction grid), then `refine(probs, rgb uint8 (H,W,3))` when given (CRF with
    crf.iterations I; I = 0 leaves the network's output as it is)."""

    name = "segmenter"

    def __init__(self, ckpt_path: str | None, refine: Callable | None = None, iterations: int = 0,
                 device: str = "cpu", threads: int | None = None):
        self.ckpt_path = ckpt_path
        self.device = torch.device("cuda" if device == "cuda" and torch.cuda.is_available() else "cpu")
        self.refine = refine if int(iterations) > 0 else None
        self.iterations = int(iterations)
        self.net, self.meta = None, {}
        if threads:
            torch.set_num_threads(int(threads))
        if ckpt_path:
            self.net, self.meta = load_segmenter(ckpt_path)
            self.net.to(self.device)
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

    @torch.no_grad()
    def __call__(self, frame: RGBDFrame) -> tuple[Tensor, Tensor]:
        self.check()
        rgbd = normalize_rgbd(frame.rgb, frame.depth, self.max_depth)[None].to(self.device)
        probs = torch.softmax(predict_logits(self.net, rgbd)[0].float(), dim=0).cpu()
        if self.refine is not None:
            rgb = (frame.rgb.permute(1, 2, 0).clamp(0, 1) * 255 + 0.5).to(torch.uint8).numpy()
            probs = torch.as_tensor(self.refine(probs, rgb), dtype=torch.float32)
        return probs, torch.ones(frame.height, frame.width, dtype=torch.bool)

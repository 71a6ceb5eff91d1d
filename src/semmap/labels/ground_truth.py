"""labels=gt and labels=gt_noisy: the frame's ground truth as one-hot probabilities, clean or corrupted."""

from __future__ import annotations

import zlib

import torch
from torch import Tensor

from semmap.classes import NUM_CLASSES, UNLABELLED
from semmap.errors import ConfigError
from semmap.types import LabelPrediction, RGBDFrame
from semmap.utils.probabilities import one_hot, one_hot_first


def require_label(frame: RGBDFrame, source: str) -> Tensor:
    """The frame's label (H,W); a ConfigError naming the frame and labels=`source` when it has none."""
    if frame.label is None:
        raise ConfigError(f"labels={source} needs ground-truth labels, but frame {frame.scene}/{frame.frame_id} "
                          "has none (use a labelled dataset or labels=segmenter)")
    return frame.label


def one_hot_chw(label: Tensor, num_classes: int) -> Tensor:
    """Class ids (H,W) -> one-hot probabilities (C,H,W) float32, contiguous."""
    return one_hot_first(label, num_classes)


class GroundTruthLabels:
    """The oracle: the frame's ground-truth labels as one-hot probabilities (unlabelled pixels: no prediction)."""

    name = "gt"

    def __init__(self, num_classes: int = NUM_CLASSES):
        self.num_classes = int(num_classes)

    def __call__(self, frame: RGBDFrame) -> LabelPrediction:
        label = require_label(frame, self.name)
        return LabelPrediction(one_hot_chw(label, self.num_classes), label != UNLABELLED)


class NoisyGroundTruthLabels:
    """Ground truth corrupted as in the Sem-SLAM noise ablation (its Table 5).

    gaussian: N(0, level^2) added to each class probability of the one-hot labels, clipped at 0, renormalised.
    salt_pepper: a fraction `level` of the pixels gets a class drawn uniformly from 1..C-1 (one-hot).
    The noise of a frame depends only on seed, scene and frame id, so runs are reproducible.
    """

    name = "gt_noisy"
    KINDS = ("gaussian", "salt_pepper")

    def __init__(self, noise: str = "gaussian", level: float = 0.1, seed: int = 0, num_classes: int = NUM_CLASSES):
        if noise not in self.KINDS:
            raise ConfigError(f"labels.noise must be one of {', '.join(self.KINDS)}, got {noise!r}")
        if not 0.0 <= float(level) <= 1.0:
            raise ConfigError(f"labels.level must lie in [0, 1], got {level}")
        self.noise, self.level, self.seed, self.num_classes = noise, float(level), int(seed), int(num_classes)

    def generator(self, frame: RGBDFrame) -> torch.Generator:
        key = zlib.crc32(f"{self.seed}/{frame.scene}/{frame.frame_id}".encode())
        return torch.Generator().manual_seed(key)

    def __call__(self, frame: RGBDFrame) -> LabelPrediction:
        label = require_label(frame, self.name)
        labelled = label != UNLABELLED
        gen = self.generator(frame)
        if self.noise == "salt_pepper":
            flip = torch.rand(label.shape, generator=gen) < self.level
            random = torch.randint(1, self.num_classes, label.shape, generator=gen)
            label = torch.where(flip & labelled, random, label)
            return LabelPrediction(one_hot_chw(label, self.num_classes), labelled)
        probs = one_hot(label, self.num_classes).permute(2, 0, 1)  # a (C,H,W) view, as before: the sums keep their order
        probs = probs + torch.randn(probs.shape, generator=gen) * self.level
        probs[UNLABELLED] = 0.0
        probs = probs.clamp_min(0.0)
        total = probs.sum(dim=0, keepdim=True)
        fallback = one_hot(label, self.num_classes).permute(2, 0, 1)
        return LabelPrediction(torch.where(total > 0, probs / total.clamp_min(1e-12), fallback).contiguous(), labelled)

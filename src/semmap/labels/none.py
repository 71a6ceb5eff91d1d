"""labels=none: no semantic input (frames without labels, such as 7-Scenes): every pixel unlabelled."""

from __future__ import annotations

import torch

from semmap.classes import NUM_CLASSES
from semmap.types import LabelPrediction, RGBDFrame


class NoLabels:
    """Uniform probabilities and no labelled pixel: the semantic and feature losses take no part."""

    name = "none"

    def __init__(self, num_classes: int = NUM_CLASSES):
        self.num_classes = int(num_classes)

    def __call__(self, frame: RGBDFrame) -> LabelPrediction:
        H, W = frame.depth.shape[-2:]
        probs = torch.full((self.num_classes, H, W), 1.0 / self.num_classes)
        return LabelPrediction(probs, torch.zeros(H, W, dtype=torch.bool))

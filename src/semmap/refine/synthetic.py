"""Stand-in network outputs made from ground truth: coarse (1/8), blurred and corrupted near edges."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.classes import NUM_CLASSES, UNLABELLED

UNLABELLED_LOGIT = -1.0e4  # as the segmenters give class 0


def edge_band(label: Tensor, width: int) -> Tensor:
    """(H,W) bool: pixels within `width` pixels of a change of label."""
    x = label[None, None].float()
    k = 2 * width + 1
    hi = F.max_pool2d(x, k, stride=1, padding=width)
    lo = -F.max_pool2d(-x, k, stride=1, padding=width)
    return (hi != lo)[0, 0]


def coarse_probs(label: Tensor, num_classes: int = NUM_CLASSES, scale: int = 8, confidence: float = 4.0,
                 noise: float = 1.0, edge_width: int = 6, edge_flip: float = 0.5, seed: int = 0) -> Tensor:
    """Ground truth (H,W) -> probabilities (C,H,W) shaped like a segmenter's bilinearly upsampled output.

    Within edge_width pixels of a label change, a fraction edge_flip of the pixels take a random other class;
    the one-hot labels are then averaged over scale x scale blocks (the network's 1/8 grid), given Gaussian
    noise of std `noise` there, times `confidence`, and upsampled bilinearly. Class 0 is never likely.
    """
    g = torch.Generator().manual_seed(seed)
    H, W = label.shape
    corrupt = label.clone()
    flip = edge_band(label, edge_width) & (torch.rand(H, W, generator=g) < edge_flip)
    corrupt[flip] = torch.randint(1, num_classes, (int(flip.sum()),), generator=g)
    onehot = F.one_hot(corrupt, num_classes).permute(2, 0, 1).float()
    onehot[UNLABELLED] = 0
    h, w = -(-H // scale), -(-W // scale)
    coarse = F.adaptive_avg_pool2d(onehot[None], (h, w))
    logits = confidence * coarse + noise * torch.randn(coarse.shape, generator=g)
    logits = F.interpolate(logits, size=(H, W), mode="bilinear", align_corners=False)[0]
    logits[UNLABELLED] = UNLABELLED_LOGIT
    return torch.softmax(logits, 0)

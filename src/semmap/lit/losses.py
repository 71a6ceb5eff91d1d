"""Class-weighted cross-entropy for segmentation: inverse-frequency weights, no loss on unlabelled pixels."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.classes import UNLABELLED


def inverse_frequency_weights(frequencies: Tensor, ignore_index: int = UNLABELLED, power: float = 1.0) -> Tensor:
    """(K,) class frequencies -> (K,) weights proportional to frequency^-power, mean 1 over the classes present.

    power 1 is plain inverse frequency; 0.5 (square root) is gentler: rare classes still count more, but the
    commonest ones (walls, floors) are not weighted down so far that the net trades them for rare ones.
    Classes absent from the training split (frequency 0) and the ignored class get weight 0, never inf/NaN.
    """
    frequencies = frequencies.double()
    present = frequencies > 0
    present[ignore_index] = False
    weights = torch.zeros_like(frequencies)
    if present.any():
        weights[present] = frequencies[present] ** -float(power)
        weights[present] /= weights[present].mean()
    return weights.float()


def weighted_cross_entropy(logits: Tensor, label: Tensor, weights: Tensor, ignore_index: int = UNLABELLED) -> Tensor:
    """logits (B,K,H,W), label (B,H,W) -> weighted mean NLL over labelled pixels (0 when there are none)."""
    total = F.cross_entropy(logits, label, weight=weights, ignore_index=ignore_index, reduction="sum")
    valid = label != ignore_index
    norm = weights.to(logits.dtype)[label[valid]].sum()
    return total / norm.clamp_min(torch.finfo(logits.dtype).eps)

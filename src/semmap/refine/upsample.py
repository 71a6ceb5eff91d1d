"""From the network's 1/8 logits to full-size class probabilities."""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.errors import SemmapError
from semmap.utils.probabilities import predicted_labels


def upsample_logits(logits: Tensor, size: tuple[int, int]) -> Tensor:
    """Bilinear upsampling (align_corners=False). logits (C,h,w) or (B,C,h,w) -> (C,H,W) or (B,C,H,W)."""
    if logits.ndim not in (3, 4):
        raise SemmapError(f"logits must be (C,h,w) or (B,C,h,w), got shape {tuple(logits.shape)}")
    batch = logits if logits.ndim == 4 else logits[None]
    out = F.interpolate(batch.float(), size=tuple(size), mode="bilinear", align_corners=False)
    return out if logits.ndim == 4 else out[0]


def probabilities(logits: Tensor, dim: int = -3) -> Tensor:
    """Softmax over the class axis (default -3, for (...,C,H,W)); NaN or infinite logits are an error."""
    if not bool(torch.isfinite(logits).all()):
        raise SemmapError("logits hold NaN or infinite values; the network output is not usable")
    return torch.softmax(logits.float(), dim=dim)


def labels(probs: Tensor) -> Tensor:
    """Class probabilities (...,C,H,W) -> class ids (...,H,W) in 1..C-1 (class 0, unlabelled, never wins)."""
    return predicted_labels(probs, dim=-3)

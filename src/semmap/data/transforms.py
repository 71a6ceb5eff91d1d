"""Network input normalisation and the paired RGB-D-label training augmentation."""

from __future__ import annotations

import math

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.classes import UNLABELLED
from semmap.errors import ConfigError


def normalize_rgbd(rgb: Tensor, depth: Tensor, max_depth: float) -> Tensor:
    """rgb (...,3,H,W) in [0,1], depth (...,1,H,W) metres -> (...,4,H,W) in [-1,1] (depth clipped at max_depth)."""
    return torch.cat([rgb * 2.0 - 1.0, (depth / max_depth).clamp(0.0, 1.0) * 2.0 - 1.0], dim=-3)


def rescale(rgb: Tensor, depth: Tensor, label: Tensor, factor: float) -> tuple[Tensor, Tensor, Tensor]:
    """Resize by a linear factor: rgb bilinear, depth and label nearest, pixel centres aligned.

    (3,H,W), (1,H,W), (H,W) -> the same at round(H * factor) x round(W * factor)."""
    H, W = label.shape
    size = (max(1, round(H * factor)), max(1, round(W * factor)))
    rgb = F.interpolate(rgb[None], size=size, mode="bilinear", align_corners=False, antialias=factor < 1)[0]
    depth = F.interpolate(depth[None], size=size, mode="nearest-exact")[0]
    label = F.interpolate(label[None, None].float(), size=size, mode="nearest-exact")[0, 0].long()
    return rgb, depth, label


def random_crop(rgb: Tensor, depth: Tensor, label: Tensor, size: tuple[int, int], generator=None):
    """A random size[0] x size[1] window; smaller images are padded (rgb, depth 0, label unlabelled)."""
    ch, cw = size
    H, W = label.shape
    pad_h, pad_w = max(ch - H, 0), max(cw - W, 0)
    if pad_h or pad_w:
        rgb = F.pad(rgb, (0, pad_w, 0, pad_h), value=0.0)
        depth = F.pad(depth, (0, pad_w, 0, pad_h), value=0.0)
        label = F.pad(label, (0, pad_w, 0, pad_h), value=UNLABELLED)
        H, W = label.shape
    top = int(torch.randint(0, H - ch + 1, (1,), generator=generator))
    left = int(torch.randint(0, W - cw + 1, (1,), generator=generator))
    return rgb[:, top:top + ch, left:left + cw], depth[:, top:top + ch, left:left + cw], label[top:top + ch, left:left + cw]


class TrainAugment:
    """Random rescale by area in scale_area, random crop, horizontal flip; then normalise to [-1,1].

    Returns rgbd (4,crop_h,crop_w) float32 and label (crop_h,crop_w) int64.
    """

    def __init__(self, crop_size=(224, 224), scale_area=(0.25, 1.0), flip: bool = True, max_depth: float = 10.0):
        lo, hi = (float(v) for v in scale_area)
        if not 0 < lo <= hi:
            raise ConfigError(f"scale_area must be 0 < min <= max, got {list(scale_area)}")
        self.crop_size = tuple(int(v) for v in crop_size)
        self.scale_area = (lo, hi)
        self.flip = flip
        self.max_depth = float(max_depth)

    def __call__(self, rgb: Tensor, depth: Tensor, label: Tensor, generator=None) -> tuple[Tensor, Tensor]:
        area = float(torch.empty(1).uniform_(*self.scale_area, generator=generator))
        rgb, depth, label = rescale(rgb, depth, label, math.sqrt(area))
        rgb, depth, label = random_crop(rgb, depth, label, self.crop_size, generator)
        if self.flip and bool(torch.rand(1, generator=generator) < 0.5):
            rgb, depth, label = rgb.flip(-1), depth.flip(-1), label.flip(-1)
        return normalize_rgbd(rgb, depth, self.max_depth), label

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
    """Resize by a linear factor: (3,H,W), (1,H,W), (H,W) -> the same at round(H * factor) x round(W * factor)."""
    H, W = label.shape
    return resize(rgb, depth, label, (max(1, round(H * factor)), max(1, round(W * factor))))


def resize(rgb: Tensor, depth: Tensor, label: Tensor, size: tuple[int, int]) -> tuple[Tensor, Tensor, Tensor]:
    """Resize to size = (h, w): rgb bilinear (antialiased when shrinking), depth and label nearest, centres aligned."""
    size = (int(size[0]), int(size[1]))
    shrink = size[0] < label.shape[0] or size[1] < label.shape[1]
    rgb = F.interpolate(rgb[None], size=size, mode="bilinear", align_corners=False, antialias=shrink)[0]
    depth = F.interpolate(depth[None], size=size, mode="nearest-exact")[0]
    label = F.interpolate(label[None, None].float(), size=size, mode="nearest-exact")[0, 0].long()
    return rgb, depth, label


def pad_to(rgb: Tensor, depth: Tensor, label: Tensor, size: tuple[int, int]):
    """Pad bottom and right to at least size (rgb and depth 0, label unlabelled)."""
    H, W = label.shape
    pad_h, pad_w = max(size[0] - H, 0), max(size[1] - W, 0)
    if pad_h or pad_w:
        rgb = F.pad(rgb, (0, pad_w, 0, pad_h), value=0.0)
        depth = F.pad(depth, (0, pad_w, 0, pad_h), value=0.0)
        label = F.pad(label, (0, pad_w, 0, pad_h), value=UNLABELLED)
    return rgb, depth, label


def crop_at(rgb: Tensor, depth: Tensor, label: Tensor, size: tuple[int, int], top: int, left: int):
    """The size[0] x size[1] window at (top, left); a frame smaller than size is padded first (see pad_to)."""
    rgb, depth, label = pad_to(rgb, depth, label, size)
    ch, cw = size
    return rgb[:, top:top + ch, left:left + cw], depth[:, top:top + ch, left:left + cw], label[top:top + ch, left:left + cw]


def random_crop(rgb: Tensor, depth: Tensor, label: Tensor, size: tuple[int, int], generator=None):
    """A random size[0] x size[1] window; smaller images are padded (rgb, depth 0, label unlabelled)."""
    H, W = (max(a, b) for a, b in zip(label.shape, size))
    top = int(torch.randint(0, H - size[0] + 1, (1,), generator=generator))
    left = int(torch.randint(0, W - size[1] + 1, (1,), generator=generator))
    return crop_at(rgb, depth, label, size, top, left)


def window_around(label: Tensor, size: tuple[int, int], generator=None) -> tuple[int, int] | None:
    """(top, left) of a size window holding a random pixel of a class drawn uniformly among label's classes.

    The pixel lies at a uniformly random place inside the window (the window kept inside the frame where it fits);
    None when label has no labelled pixel."""
    present = torch.bincount(label.reshape(-1).long()).nonzero().reshape(-1)
    present = present[present != UNLABELLED]
    if present.numel() == 0:
        return None
    cls = present[int(torch.randint(0, present.numel(), (1,), generator=generator))]
    where = (label.reshape(-1) == cls).nonzero().reshape(-1)
    pixel = int(where[int(torch.randint(0, where.numel(), (1,), generator=generator))])
    H, W = label.shape
    y, x = divmod(pixel, W)
    top = y - int(torch.randint(0, size[0], (1,), generator=generator))
    left = x - int(torch.randint(0, size[1], (1,), generator=generator))
    return min(max(top, 0), max(H - size[0], 0)), min(max(left, 0), max(W - size[1], 0))


class TrainAugment:
    """Random rescale by area in scale_area, random crop, horizontal flip; then normalise to [-1,1].

    The crop is cut at the source's scale (a window of crop_size / sqrt(area)) and then resized to crop_size, so
    each sample resizes only its crop's pixels, not the whole frame. With probability class_focus the window is
    placed around a pixel of a class drawn uniformly among the frame's classes (class-balanced crops: rare classes
    such as sinks and counters are seen far more often than their pixel share), otherwise anywhere.

    Returns rgbd (4,crop_h,crop_w) float32 and label (crop_h,crop_w) int64.
    """

    def __init__(self, crop_size=(224, 224), scale_area=(0.25, 1.0), flip: bool = True, max_depth: float = 10.0,
                 class_focus: float = 0.0):
        lo, hi = (float(v) for v in scale_area)
        if not 0 < lo <= hi:
            raise ConfigError(f"scale_area must be 0 < min <= max, got {list(scale_area)}")
        if not 0.0 <= float(class_focus) <= 1.0:
            raise ConfigError(f"class_focus must be a probability in [0, 1], got {class_focus}")
        self.crop_size = tuple(int(v) for v in crop_size)
        self.scale_area = (lo, hi)
        self.flip = flip
        self.max_depth = float(max_depth)
        self.class_focus = float(class_focus)

    def __call__(self, rgb: Tensor, depth: Tensor, label: Tensor, generator=None) -> tuple[Tensor, Tensor]:
        area = float(torch.empty(1).uniform_(*self.scale_area, generator=generator))
        factor = math.sqrt(area)
        # the window that the rescale maps onto the crop, cut first: only the crop's pixels are resized
        window = tuple(max(1, round(c / factor)) for c in self.crop_size)
        corner = None
        if self.class_focus > 0 and float(torch.rand(1, generator=generator)) < self.class_focus:
            corner = window_around(label, window, generator)
        if corner is None:
            rgb, depth, label = random_crop(rgb, depth, label, window, generator)
        else:
            rgb, depth, label = crop_at(rgb, depth, label, window, *corner)
        rgb, depth, label = resize(rgb, depth, label, self.crop_size)
        if self.flip and bool(torch.rand(1, generator=generator) < 0.5):
            rgb, depth, label = rgb.flip(-1), depth.flip(-1), label.flip(-1)
        return normalize_rgbd(rgb, depth, self.max_depth), label

"""Frames as map input: the prediction grid (crop c, rescale r) and valid depth (unprojection: geometry.projection)."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.types import RGBDFrame


@dataclass
class LabelledFrame:
    """A frame on its prediction grid with class probabilities.

    frame: RGBDFrame on the grid (T_wc = the pose used for mapping); probs (C,h,w) float32 summing to one
    over classes; labelled (h,w) bool: pixels that carry a prediction; index: the frame's index in its scene.
    """

    frame: RGBDFrame
    probs: Tensor
    labelled: Tensor
    index: int = -1


def check_crop_rescale(crop: float, rescale: float) -> None:
    for name, value in (("map.crop", crop), ("map.rescale", rescale)):
        if not 0.0 < float(value) <= 1.0:
            raise ConfigError(f"{name} must lie in (0, 1], got {value}")


def crop_window(height: int, width: int, crop: float) -> tuple[int, int, int, int]:
    """The centred window (top, left, h, w) keeping a fraction `crop` of each side."""
    h, w = max(1, round(height * crop)), max(1, round(width * crop))
    return (height - h) // 2, (width - w) // 2, h, w


def prediction_grid(frame: RGBDFrame, crop: float = 1.0, rescale: float = 1.0) -> RGBDFrame:
    """The frame cropped to its central `crop` fraction then resized by `rescale` (the seed's c and r).

    rgb is resized with area averaging, depth and label with nearest neighbour; K follows. The identity when
    crop = rescale = 1.
    """
    check_crop_rescale(crop, rescale)
    if crop == 1.0 and rescale == 1.0:
        return frame
    top, left, h, w = crop_window(frame.height, frame.width, crop)
    intr = frame.intrinsics.cropped(top, left, h, w)
    rgb = frame.rgb[:, top:top + h, left:left + w]
    depth = frame.depth[:, top:top + h, left:left + w]
    label = None if frame.label is None else frame.label[top:top + h, left:left + w]
    if rescale != 1.0:
        H, W = max(1, round(h * rescale)), max(1, round(w * rescale))
        rgb = torch.from_numpy(cv2.resize(np.ascontiguousarray(rgb.permute(1, 2, 0).numpy()), (W, H),
                                          interpolation=cv2.INTER_AREA)).permute(2, 0, 1).contiguous()
        depth = torch.from_numpy(cv2.resize(depth[0].numpy(), (W, H), interpolation=cv2.INTER_NEAREST_EXACT))[None]
        if label is not None:
            label = torch.from_numpy(cv2.resize(label.numpy().astype(np.int32), (W, H),
                                                interpolation=cv2.INTER_NEAREST_EXACT).astype(np.int64))
        intr = intr.resized(H, W)
    return frame.with_(rgb=rgb.contiguous(), depth=depth.contiguous(), label=label, K=intr.K)


def grid_to_frame_pixels(uv: Tensor, frame_hw: tuple[int, int], crop: float, rescale: float) -> Tensor:
    """Pixel coordinates (N,2) (u, v) of the full frame -> the same points on the prediction grid."""
    top, left, h, w = crop_window(*frame_hw, crop)
    H, W = max(1, round(h * rescale)), max(1, round(w * rescale))
    scale = torch.tensor([W / w, H / h], dtype=uv.dtype)
    return (uv - torch.tensor([left, top], dtype=uv.dtype) + 0.5) * scale - 0.5


def depth_validity(depth: Tensor, min_depth: float, max_depth: float) -> tuple[Tensor, dict[str, int]]:
    """(H,W) metres -> usable (H,W) bool and counts of the pixels left out: no reading (0, NaN) or out of range."""
    finite = torch.isfinite(depth)
    reading = finite & (depth > 0)
    in_range = reading & (depth >= min_depth) & (depth <= max_depth)
    return in_range, {"no_depth": int((~reading).sum()), "out_of_range": int((reading & ~in_range).sum())}

"""Image panels for TensorBoard: RGB, depth, ground truth and prediction side by side, in the class colours."""

from __future__ import annotations

import matplotlib
import numpy as np
from torch import Tensor

from semmap.classes import PALETTE, colorize


def depth_colours(depth: Tensor, max_depth: float) -> np.ndarray:
    """(H,W) metres -> (H,W,3) uint8 turbo colours; no reading (0) is black."""
    d = depth.detach().cpu().float().numpy()
    rgb = matplotlib.colormaps["turbo"](np.clip(d / max_depth, 0, 1))[..., :3]
    rgb[d <= 0] = 0
    return (rgb * 255).astype(np.uint8)


def panel_row(rgb: Tensor, depth: Tensor, label: Tensor, pred: Tensor, max_depth: float, stride: int = 2,
              palette: np.ndarray = PALETTE) -> np.ndarray:
    """rgb (3,H,W) [0,1], depth (1,H,W), label and pred (H,W) -> (H/stride, 4W/stride, 3) uint8."""
    tiles = [(rgb.detach().cpu().permute(1, 2, 0).clamp(0, 1).numpy() * 255).astype(np.uint8),
             depth_colours(depth[0], max_depth), colorize(label, palette), colorize(pred, palette)]
    return np.concatenate([t[::stride, ::stride] for t in tiles], axis=1)


def stack_rows(rows: list[np.ndarray]) -> np.ndarray:
    """Rows of possibly different widths -> one (sum H, max W, 3) image, padded with black."""
    width = max(r.shape[1] for r in rows)
    return np.concatenate([np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in rows], axis=0)

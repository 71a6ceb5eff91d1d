"""The box a field covers: from the frames' depth and poses, or given; it must hold every camera."""

from __future__ import annotations

import torch
from torch import Tensor

from semmap.errors import ConfigError
from semmap.geometry.projection import unproject_pixels


def bounds_from_views(depths: list[Tensor], Ks: list[Tensor], T_wcs: list[Tensor], margin: float = 0.2,
                      stride: int = 4) -> tuple[Tensor, Tensor]:
    """(lo (3,), hi (3,)): the box of every `stride`-th pixel's unprojected depth and of the cameras, grown by
    `margin` metres. depths (H,W) metres (0 = none), Ks (3,3), T_wcs (4,4)."""
    points = []
    for depth, K, T_wc in zip(depths, Ks, T_wcs):
        d = depth[::stride, ::stride]
        K = K.clone().to(torch.float32)
        K[:2] /= stride  # pixel (i, j) of the thinned grid is pixel (stride i, stride j) of the frame
        p, _ = unproject_pixels(d, K, T_wc.to(torch.float32), d > 0)
        points += [p, T_wc[:3, 3].to(torch.float32)[None]]
    if not points:
        raise ConfigError("no frames to take the scene bounds from")
    cloud = torch.cat(points)
    return cloud.min(dim=0).values - margin, cloud.max(dim=0).values + margin


def check_bounds(lo: Tensor, hi: Tensor, cameras_w: Tensor, key: str = "mapper.bounds") -> None:
    """ConfigError unless lo < hi on every axis and every camera centre (N,3) lies in the box."""
    lo, hi = torch.as_tensor(lo, dtype=torch.float32), torch.as_tensor(hi, dtype=torch.float32)
    if lo.shape != (3,) or hi.shape != (3,) or not bool((lo < hi).all()):
        raise ConfigError(f"{key}={[lo.tolist(), hi.tolist()]}: must be [[x0, y0, z0], [x1, y1, z1]] with x0 < x1, "
                          "y0 < y1, z0 < z1 (metres)")
    outside = ((cameras_w < lo) | (cameras_w > hi)).any(dim=1)
    if bool(outside.any()):
        k = int(outside.nonzero()[0])
        raise ConfigError(f"{key}={[lo.tolist(), hi.tolist()]} does not contain the cameras: {int(outside.sum())} "
                          f"of {len(cameras_w)} lie outside (the first at {[round(v, 2) for v in cameras_w[k].tolist()]})")

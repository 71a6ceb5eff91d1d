"""Coherent rays: skip the stretches of a depth image's rays that neighbouring rays are known to cross."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor


def _sliding_min(x: Tensor, r: int, dim: int, outside: float = 0.0) -> Tensor:
    """Minimum over the window [i-r, i+r] along dim, `outside` beyond the ends (log-doubling: O(log r) passes)."""
    n = x.shape[dim]
    pad = [0, 0] * (x.dim() - 1 - (dim % x.dim())) + [r, r]
    y = F.pad(x, pad, value=outside)
    length, span = 2 * r + 1, 1
    while span * 2 <= length:  # y[i] = min(x_padded[i .. i+2*span-1])
        shifted = y.narrow(dim, span, y.shape[dim] - span)
        y = torch.minimum(y.narrow(dim, 0, y.shape[dim] - span), shifted)
        span *= 2
    return torch.minimum(y.narrow(dim, 0, n), y.narrow(dim, length - span, n))


def box_min(image: Tensor, r: int, outside: float = 0.0) -> Tensor:
    """(H,W) -> (H,W) minimum over the (2r+1)^2 window around each pixel, `outside` beyond the image."""
    return _sliding_min(_sliding_min(image, r, 0, outside), r, 1, outside)


def first_valid_of_blocks(valid: Tensor, s: int) -> tuple[Tensor, Tensor]:
    """Row and column (B,) of the first valid pixel, in raster order, of each s x s block of valid (H,W) that
    has one."""
    H, W = valid.shape
    Hb, Wb = -(-H // s), -(-W // s)
    padded = F.pad(valid.to(torch.uint8), (0, Wb * s - W, 0, Hb * s - H))
    blocks = padded.reshape(Hb, s, Wb, s).permute(0, 2, 1, 3).reshape(Hb, Wb, s * s)
    first = blocks.argmax(dim=2)  # the first maximal value: the first valid pixel (0 when there is none)
    has = blocks.amax(dim=2).bool()
    rows = torch.arange(Hb, device=valid.device)[:, None] * s + torch.div(first, s, rounding_mode="floor")
    cols = torch.arange(Wb, device=valid.device)[None, :] * s + first % s
    return rows[has], cols[has]


@dataclass(frozen=True)
class CoherentRays:
    """Skip the stretches of rays that neighbouring rays of the same depth image are known to cross.

    Rays from neighbouring pixels cross the same voxels until they come near a surface. The rays of a sparse
    grid (every strides[0]-th pixel: the first valid one of each block) are traversed whole; a ray of a finer
    level (stride strides[k], then every pixel) starts `margin` voxels before the nearest surface that any
    valid pixel within window * (coarser stride) pixels of it sees, and no later than the depth where a
    voxel's image shrinks below the coarser stride. Rays near the image border traverse whole. Finest-level
    rays whose window is flat (depth spread under flat_skip voxels; inf: every one) add nothing but their end
    voxel; the others traverse at most their last finest_tail voxels (None: from the window rule). Of the
    rays left whose stretch starts and ends in the same voxels, scan_keys casts one.
    """

    strides: tuple[int, ...] = (8, 4, 2)
    window: float = 1.5
    margin: float = 1.0
    flat_skip: float = 4.0
    finest_tail: float | None = 1.0

    def starts(self, depth: Tensor, valid: Tensor, resolution: float, focal: float) -> Tensor:
        """(H,W) fraction of each pixel's ray (camera z depth (H,W) metres) before which it is skipped;
        1 = only its end voxel."""
        strides = tuple(int(s) for s in self.strides)
        H, W = depth.shape[-2:]
        device = depth.device
        big = torch.finfo(depth.dtype).max
        level = torch.full((H, W), len(strides), dtype=torch.int64, device=device)  # finest: the rest
        for k in range(len(strides) - 1, -1, -1):  # coarser levels overwrite finer ones
            rows, cols = first_valid_of_blocks(valid, strides[k])
            level[rows, cols] = k
        z = torch.where(valid, depth, torch.full_like(depth, big))
        start = torch.zeros(H, W, dtype=depth.dtype, device=device)
        for k in range(1, len(strides) + 1):
            here = level == k
            if k == len(strides) and self.flat_skip == float("inf"):
                start = torch.where(here, torch.ones_like(start), start)  # finest rays: only their end voxel
                break
            coarser = strides[k - 1]
            r = max(1, int(round(self.window * coarser)))
            nearest = box_min(z, r)  # 0 beyond the image border: border rays traverse whole
            reach = torch.minimum(nearest - self.margin * resolution,
                                  torch.full_like(nearest, resolution * focal / coarser))
            if k == len(strides) and self.flat_skip > 0:
                farthest = -box_min(-torch.where(valid, depth, torch.zeros_like(depth)), r, -big)
                reach = torch.where((farthest - nearest) < self.flat_skip * resolution, depth, reach)
            if k == len(strides) and self.finest_tail is not None:
                reach = torch.maximum(reach, depth - self.finest_tail * resolution)
            start = torch.where(here, (reach / depth.clamp_min(1e-9)).clamp(0.0, 1.0), start)
        return torch.where(valid, start, torch.zeros_like(start))


def _one_ray_per_voxel_pair(rays: Tensor, t: Tensor, a: Tensor, b: Tensor, flat_end: Tensor, lo: Tensor,
                            strides: Tensor, cells: int) -> tuple[Tensor, Tensor]:
    """Of the rays (R,) whose traversed stretch (from fraction t (R,) of the way from a (3,) to b (N,3)) starts
    in the same voxel and ends in the same voxel, keep the first: their paths lie within a voxel of each other.
    Returns the kept rays and their t."""
    start = torch.floor(torch.addcmul(a, t[:, None], b.index_select(0, rays) - a)).long()
    pair = flat_end.index_select(0, rays) * cells + ((start - lo) * strides).sum(dim=1)
    order = torch.sort(pair, stable=True)
    firsts = torch.ones_like(order.values, dtype=torch.bool)
    firsts[1:] = order.values[1:] != order.values[:-1]
    keep = torch.sort(order.indices[firsts]).values
    return rays.index_select(0, keep), t.index_select(0, keep)

"""Z-buffered rendering of a map (points, or voxels as squares of their projected size) into a camera."""

from __future__ import annotations

import math

import torch
from torch import Tensor

from semmap.geometry.projection import project_world

DEPTH_QUANTUM = 1e-4  # metres: the z-buffer compares depths to 0.1 mm
INDEX_BITS = 40


def render_index(centres_w: Tensor, K: Tensor, T_wc: Tensor, height: int, width: int, half_size: float = 0.0,
                 near: float = 0.05, max_pairs: int = 1 << 22) -> tuple[Tensor, Tensor]:
    """Which map element each pixel sees: (H,W) int64 index into centres_w (-1: none) and (H,W) depth (inf).

    centres_w (N,3) world metres; T_wc (4,4) the camera's pose; half_size 0 draws each element into the one
    pixel its centre projects to (points), > 0 draws the square [c - half_size, c + half_size] seen at the
    depth of its face towards the camera (a voxel of side 2 * half_size). The nearest centre wins.
    """
    device = centres_w.device
    uv, z = project_world(centres_w, K, T_wc)  # (u, v) only matter in front of the camera
    front = z > near
    u, v = uv[:, 0], uv[:, 1]
    K32 = K.to(torch.float32)
    fx, fy = float(K32[0, 0]), float(K32[1, 1])
    z_front = (z - half_size).clamp_min(near)  # the face towards the camera, the widest part of the voxel's image
    ru = (half_size * fx / z_front) if half_size > 0 else torch.zeros_like(z)
    rv = (half_size * fy / z_front) if half_size > 0 else torch.zeros_like(z)
    u0 = torch.ceil(u - ru)  # the pixel centres (integers) inside [u - ru, u + ru]; at least the nearest one
    u1 = torch.floor(u + ru) + 1
    v0 = torch.ceil(v - rv)
    v1 = torch.floor(v + rv) + 1
    nearest_u, nearest_v = torch.round(u), torch.round(v)
    u0, u1 = torch.where(u1 <= u0, nearest_u, u0), torch.where(u1 <= u0, nearest_u + 1, u1)
    v0, v1 = torch.where(v1 <= v0, nearest_v, v0), torch.where(v1 <= v0, nearest_v + 1, v1)
    u0, v0 = u0.clamp(0, width), v0.clamp(0, height)
    u1, v1 = u1.clamp(0, width), v1.clamp(0, height)
    visible = front & (u1 > u0) & (v1 > v0)
    idx = visible.nonzero().squeeze(1)
    zbuf = torch.full((height * width,), torch.iinfo(torch.int64).max, dtype=torch.int64, device=device)
    if idx.numel():
        zq = torch.round(z[idx] / DEPTH_QUANTUM).long().clamp(0, (1 << (63 - INDEX_BITS)) - 1)
        key = (zq << INDEX_BITS) | idx
        w = (u1[idx] - u0[idx]).long()
        h = (v1[idx] - v0[idx]).long()
        area = w * h
        if half_size == 0:
            pixel = v0[idx].long() * width + u0[idx].long()
            zbuf.scatter_reduce_(0, pixel, key, reduce="amin")
        else:
            ends = torch.cumsum(area, 0)
            start = 0
            while start < idx.numel():
                base = int(ends[start - 1]) if start else 0
                stop = max(int(torch.searchsorted(ends, base + max_pairs, right=True)), start + 1)
                a = area[start:stop]
                owner = torch.repeat_interleave(torch.arange(start, stop, device=device), a)
                k = torch.arange(owner.numel(), device=device) - torch.repeat_interleave(torch.cumsum(a, 0) - a, a)
                ww = w.index_select(0, owner)
                px = u0[idx].long().index_select(0, owner) + k % ww
                py = v0[idx].long().index_select(0, owner) + torch.div(k, ww, rounding_mode="floor")
                zbuf.scatter_reduce_(0, py * width + px, key.index_select(0, owner), reduce="amin")
                start = stop
    hit = zbuf != torch.iinfo(torch.int64).max
    index = torch.where(hit, zbuf & ((1 << INDEX_BITS) - 1), torch.full_like(zbuf, -1))
    depth = torch.where(hit, (zbuf >> INDEX_BITS).to(torch.float32) * DEPTH_QUANTUM,
                        torch.full(zbuf.shape, math.inf, device=device))
    return index.reshape(height, width), depth.reshape(height, width)

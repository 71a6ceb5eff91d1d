"""The free and occupied voxels of one scan, as OctoMap's insertPointCloud computes them."""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torch import Tensor

from semmap.errors import SemmapError
from semmap.geometry.coherent_rays import _one_ray_per_voxel_pair
from semmap.geometry.ray_traversal import _box_strides, mark_rays, ray_voxels_flat
from semmap.geometry.voxel_keys import TREE_MAX_VAL, keys_in_range, pack_keys, scaled_coords

RANK_TABLE_CELLS = 1 << 24  # larger scan boxes find their voxels by binary search


class OutsideTreeError(SemmapError, ValueError):
    """A sensor origin beyond the 16-bit octree at the map's resolution."""


@dataclass
class ScanKeys:
    """The voxel updates of one scan, as OctoMap's insertPointCloud computes them.

    free (F,) and occupied (O,) sorted unique packed keys (disjoint: occupied wins); point_voxel (N,) index of
    each input point's voxel in `occupied`, -1 for points that do not end in a voxel (beyond max_range, or
    outside the tree); rays (int): rays traversed; voxel_steps (int): ray-voxel visits before deduplication.
    """

    free: Tensor
    occupied: Tensor
    point_voxel: Tensor
    rays: int
    voxel_steps: int


def scan_keys(origin: Tensor, points: Tensor, resolution: float, max_range: float = -1.0,
              ray_start: Tensor | None = None, max_box_cells: int = 1 << 28) -> ScanKeys:
    """Free and occupied voxels of one scan from sensor origin (3,) and end points (N,3), metres.

    OctoMap's computeUpdate: every ray marks the voxels from the origin's up to (not including) its end voxel
    free; the end voxel is occupied; a point farther than max_range (> 0) only clears free space up to
    max_range along its ray; occupied wins over free within the scan; each voxel appears once.
    ray_start (N,) optional fractions of each ray whose voxels before it are known to be crossed by other rays
    of the scan (CoherentRays.starts; 1 = none of its own); None traverses every ray whole, as OctoMap does.
    """
    device = points.device
    o32 = origin.to(device, torch.float32).reshape(3)
    p32 = points.to(torch.float32).reshape(-1, 3)
    N = p32.shape[0]
    empty = torch.empty(0, dtype=torch.int64, device=device)
    if N == 0:
        return ScanKeys(empty, empty, torch.full((0,), -1, dtype=torch.int64, device=device), 0, 0)
    a = scaled_coords(o32[None], resolution)[0]
    ka = torch.floor(a).long()
    if not bool(keys_in_range(ka[None] + TREE_MAX_VAL)[0]):
        raise OutsideTreeError(f"sensor origin {[round(v, 3) for v in origin.tolist()]} lies outside the octree at "
                               f"resolution {resolution} m (it spans +-{TREE_MAX_VAL * resolution:g} m per axis; "
                               f"are the poses in metres?)")
    far = None
    ends32 = p32
    if max_range > 0:
        delta = p32 - o32
        length = delta.norm(dim=1)
        far_mask = length > max_range
        if bool(far_mask.any()):
            far = far_mask.nonzero().squeeze(1)
            ends32 = p32.clone()
            ends32[far] = o32 + delta[far] / length[far, None] * max_range
    b = scaled_coords(ends32, resolution)
    kb = torch.floor(b).long()
    kmin, kmax = kb.amin(dim=0), kb.amax(dim=0)
    all_inside = bool(keys_in_range(torch.stack([kmin, kmax]) + TREE_MAX_VAL).all())
    inside = torch.ones(N, dtype=torch.bool, device=device) if all_inside else keys_in_range(kb + TREE_MAX_VAL)
    ray_ok = (kb != ka).any(dim=1) & inside  # a ray ending in the origin's voxel frees nothing
    hit = inside.clone()
    if far is not None:
        hit[far] = False
    if ray_start is not None:
        ray_ok &= ray_start.to(device) < 1.0
    if not all_inside:
        kb_in = kb[inside]
        kmin, kmax = (kb_in.amin(dim=0), kb_in.amax(dim=0)) if kb_in.numel() else (ka, ka)
    lo, hi = torch.minimum(kmin, ka), torch.maximum(kmax, ka)
    strides, cells = _box_strides(lo, hi)
    size = hi - lo + 1
    flat_end = ((kb - lo) * strides).sum(dim=1)
    every_hit = all_inside and far is None  # then the hits are all the points, in order
    hit_idx = None if every_hit else hit.nonzero().squeeze(1)
    flat_hit = flat_end if every_hit else flat_end.index_select(0, hit_idx)

    def per_point(voxel_of_hit: Tensor) -> Tensor:
        """(H,) occupied-voxel index of each hit -> (N,), -1 for the points that are not hits."""
        if every_hit:
            return voxel_of_hit
        out = torch.full((N,), -1, dtype=torch.int64, device=device)
        out[hit_idx] = voxel_of_hit
        return out

    def unflatten(flat: Tensor) -> Tensor:
        keys = torch.stack([flat // strides[0], (flat // strides[1]) % size[1], flat % size[2]], dim=1) + lo
        return pack_keys(keys + TREE_MAX_VAL)

    rays = ray_ok.nonzero().squeeze(1)
    if far is not None:  # truncated rays: their end voxel is not occupied, so it must not be marked
        truncated = torch.zeros(N, dtype=torch.bool, device=device)
        truncated[far] = True
        far_rays = (ray_ok & truncated).nonzero().squeeze(1)
        rays = (ray_ok & ~truncated).nonzero().squeeze(1)
    steps = 0
    if cells <= max_box_cells:
        occ_mask = torch.zeros(cells, dtype=torch.bool, device=device)
        occ_mask.index_fill_(0, flat_hit, True)
        mask = torch.zeros(cells, dtype=torch.bool, device=device)
        if rays.numel():
            first = None
            if ray_start is not None:
                t = ray_start.to(device, torch.float64).index_select(0, rays)
                rays, t = _one_ray_per_voxel_pair(rays, t, a, b, flat_end, lo, strides, cells)
            br, kbr = b.index_select(0, rays), kb.index_select(0, rays)
            if ray_start is not None:
                dom = (br - a).abs().argmax(dim=1, keepdim=True)
                am = a[dom[:, 0]]
                at = am + t * (br.gather(1, dom)[:, 0] - am)
                first = (torch.floor(at).long() - ka[dom[:, 0]]).abs() - 1
            steps += mark_rays(mask, a, br, ka, kbr, lo, strides, first)
        if far is not None and far_rays.numel():
            for flat, _ in ray_voxels_flat(a, b[far_rays], ka, kb[far_rays], lo, strides):
                mask.index_fill_(0, flat, True)
                steps += flat.numel()
        mask &= ~occ_mask
        free = unflatten(mask.nonzero().squeeze(1))
        occ_flat = occ_mask.nonzero().squeeze(1)
        if cells <= RANK_TABLE_CELLS:  # a table of ranks, only read at occupied cells
            rank = torch.empty(cells, dtype=torch.int64, device=device)
            rank.index_copy_(0, occ_flat, torch.arange(occ_flat.numel(), device=device))
            voxel_of_hit = rank.index_select(0, flat_hit)
        else:
            voxel_of_hit = torch.searchsorted(occ_flat, flat_hit)
        point_voxel = per_point(voxel_of_hit)
        occupied = unflatten(occ_flat)
    else:  # a box too large for dense masks: exact per-ray voxels, deduplicated by sorting
        kb_hit = kb if every_hit else kb.index_select(0, hit_idx)
        occupied, inverse = torch.unique(pack_keys(kb_hit + TREE_MAX_VAL), sorted=True, return_inverse=True)
        point_voxel = per_point(inverse)
        parts = []
        every = ray_ok.nonzero().squeeze(1)
        for flat, _ in ray_voxels_flat(a, b[every], ka, kb[every], lo, strides):
            steps += flat.numel()
            parts.append(torch.unique(flat))
        free = unflatten(torch.unique(torch.cat(parts))) if parts else empty
        if occupied.numel() and free.numel():
            free = free[~torch.isin(free, occupied)]
    return ScanKeys(free, occupied, point_voxel, int(inside.sum()), steps)

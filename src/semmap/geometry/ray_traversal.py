"""Voxels crossed by segments in a dense box of voxel keys: the traversal kernels behind scan_keys.

Segments are given in voxel units (float64, see voxel_keys.scaled_coords) with their floor keys; a voxel is
addressed by its flat index in the box [lo, hi] (strides from _box_strides).
"""

from __future__ import annotations

import functools
import math

import torch
from torch import Tensor


def _box_strides(lo: Tensor, hi: Tensor) -> tuple[Tensor, int]:
    size = (hi - lo + 1).tolist()
    return torch.tensor([size[1] * size[2], size[2], 1], dtype=torch.int64, device=lo.device), \
        size[0] * size[1] * size[2]


def ray_voxels_flat(a: Tensor, b: Tensor, ka: Tensor, kb: Tensor, lo: Tensor, strides: Tensor,
                    max_pairs: int = 1 << 21):
    """Yield flat box indices of the voxels each segment a->b passes through, its end voxel kb excluded.

    a (3,) or (N,3), b (N,3) float64 voxel units; ka, kb their floor keys (int64). lo (3,) box origin key and
    strides (3,) of a dense box holding every segment. Segments with ka == kb give nothing (OctoMap's rule).
    Works slab by slab along each segment's dominant axis: within one slab the segment visits 1 to 3 voxels.
    """
    N = b.shape[0]
    if a.dim() == 1:
        a = a.expand(N, 3)
        ka = ka.expand(N, 3)
    d = b - a
    dom = d.abs().argmax(dim=1)
    perm = torch.stack([dom, (dom == 0).long(), 2 - (dom == 2).long()], dim=1)  # dominant axis, then the others
    ap, dp = a.gather(1, perm), d.gather(1, perm)
    kap, kbp = ka.gather(1, perm), kb.gather(1, perm)
    lop, stp = lo[perm], strides[perm]
    step = torch.where(dp[:, 0] >= 0, 1, -1)
    n = (kbp[:, 0] - kap[:, 0]).abs()
    flat_end = ((kb - lo) * strides).sum(dim=1)
    same = (ka == kb).all(dim=1)
    counts = torch.where(same, torch.zeros_like(n), n + 1)
    ends = torch.cumsum(counts, 0)
    start = 0
    while start < N:
        # a chunk of rays whose slabs total about max_pairs
        base = int(ends[start - 1]) if start else 0
        stop = int(torch.searchsorted(ends, base + max_pairs, right=True))
        stop = max(stop, start + 1)
        sl = slice(start, stop)
        c = counts[sl]
        if int(c.sum()) == 0:
            start = stop
            continue
        ray = torch.repeat_interleave(torch.arange(start, stop, device=b.device), c)
        offset = torch.cumsum(c, 0) - c
        j = torch.arange(ray.numel(), device=b.device) - torch.repeat_interleave(offset, c)
        s, nr = step[ray], n[ray]
        a0, d0 = ap[ray, 0], dp[ray, 0]
        ka0 = kap[ray, 0]
        # t at entry (boundary j) and exit (boundary j+1) of slab j; 0 and 1 at the ends of the segment
        positive = (s > 0).long()
        bnd_in = ka0 + positive + s * (j - 1)
        safe_d0 = torch.where(d0 == 0, torch.ones_like(d0), d0)
        t_in = torch.where(j == 0, torch.zeros_like(d0), (bnd_in - a0) / safe_d0)
        t_out = torch.where(j == nr, torch.ones_like(d0), (bnd_in + s - a0) / safe_d0)
        km = ka0 + s * j
        flat = (km - lop[ray, 0]) * stp[ray, 0]
        keys_in, keys_out, t_cross = [], [], []
        for axis in (1, 2):
            au, du = ap[ray, axis], dp[ray, axis]
            k_in = torch.where(j == 0, kap[ray, axis], torch.floor(au + t_in * du).long())
            k_out = torch.where(j == nr, kbp[ray, axis], torch.floor(au + t_out * du).long())
            k_out = torch.minimum(torch.maximum(k_out, k_in - 1), k_in + 1)
            safe_du = torch.where(du == 0, torch.ones_like(du), du)
            t_cross.append((torch.maximum(k_in, k_out) - au) / safe_du)
            keys_in.append((k_in - lop[ray, axis]) * stp[ray, axis])
            keys_out.append((k_out - lop[ray, axis]) * stp[ray, axis])
        cu, cv = keys_in[0] != keys_out[0], keys_in[1] != keys_out[1]
        u_first = t_cross[0] < t_cross[1]
        v0 = flat + keys_in[0] + keys_in[1]
        vmid = flat + torch.where(u_first, keys_out[0] + keys_in[1], keys_in[0] + keys_out[1])
        vend = flat + keys_out[0] + keys_out[1]
        fe = flat_end[ray]
        out = torch.cat([v0[v0 != fe], vmid[(cu & cv) & (vmid != fe)], vend[(cu | cv) & (vend != fe)]])
        yield out, int(ray.numel())
        start = stop


def _length_buckets(count: Tensor, max_points: int, slack: float = 1.25) -> list[Tensor]:
    """Ray indices grouped by similar point counts (within a factor `slack`), about max_points points each."""
    order = torch.argsort(count)
    sorted_count = count.index_select(0, order)
    cls = torch.floor(torch.log(sorted_count.double()) / math.log(slack)).long()
    classes, sizes = torch.unique_consecutive(cls, return_counts=True)
    buckets, start = [], 0
    for size in sizes.tolist():
        longest = int(sorted_count[start + size - 1])
        per = max(1, max_points // max(longest, 1))
        for first in range(start, start + size, per):
            buckets.append(order[first:min(first + per, start + size)])
        start += size
    return buckets


def _mark_rays_fast(mask: Tensor, a: Tensor, b: Tensor, ka: Tensor, kb: Tensor, lo: Tensor, strides: Tensor,
                    first_slab: Tensor | None = None, max_points: int = 1 << 17) -> int:
    """Mark in the flat box `mask` every voxel the segments a->b pass through, their end voxels included.

    a (3,) float64 origin and b (N,3) ends in voxel units, ka / kb their floor keys. Along its dominant axis m,
    each ray is the sequence of its crossings of the planes m = const (plus both ends): the
    voxels of slab j are the ones holding crossings j and j+1, and the corner voxel between them when the ray
    changes both other keys inside the slab. Rays of similar length are laid out as one (R, L) block; a
    shorter ray repeats its end point, whose voxel is marked anyway. first_slab (N,) skips each ray's slabs
    before it. Returns the number of ray-voxel visits.
    """
    d = b - a
    dom = d.abs().argmax(dim=1)
    # per ray: the dominant axis m and the two others (u, v), with the box strides along each
    perm = torch.stack([dom, (dom == 0).long(), 2 - (dom == 2).long()], dim=1)
    ap, dp = a[perm], d.gather(1, perm)
    kap, kbm = ka[perm], kb.gather(1, perm[:, :1])[:, 0]
    stp = strides[perm].to(torch.float64)
    lop = lo[perm]
    dm = dp[:, 0]
    step = torch.where(dm >= 0, 1, -1)
    n = (kbm - kap[:, 0]).abs()
    ru, rv = dp[:, 1] / dm, dp[:, 2] / dm
    plane0 = kap[:, 0] + (step > 0).long() - step  # crossing j >= 1 lies on the plane plane0 + step * j
    j0 = torch.zeros_like(n) if first_slab is None else torch.minimum(first_slab.clamp_min(0), n)
    offset = (((kap[:, 0] - lop[:, 0]) * strides[perm[:, 0]]) - lop[:, 1] * strides[perm[:, 1]]
              - lop[:, 2] * strides[perm[:, 2]]).to(torch.float64)
    bu, bv = b.gather(1, perm[:, 1:2])[:, 0], b.gather(1, perm[:, 2:3])[:, 0]
    fconst = torch.stack([ap[:, 1] + (plane0 - ap[:, 0]) * ru, step * ru, ap[:, 2] + (plane0 - ap[:, 0]) * rv,
                          step * rv, bu, bv, step * stp[:, 0], stp[:, 1], stp[:, 2], offset, ap[:, 1], ap[:, 2]],
                         dim=1)
    iconst = torch.stack([j0, n + 1], dim=1)
    count = n + 2 - j0  # the points j0 .. n+1 of each ray
    visits = 0
    for rays in _length_buckets(count, max_points):
        L = int(count[rays[-1]])
        fc, ic = fconst.index_select(0, rays), iconst.index_select(0, rays)
        n1 = ic[:, 1:2]
        J = torch.minimum(ic[:, 0:1] + torch.arange(L, device=ic.device), n1)  # (R,L), padded with the end point
        Jf = J.to(torch.float64)
        at_end = J == n1
        pu = torch.where(at_end, fc[:, 4:5], torch.addcmul(fc[:, 0:1], Jf, fc[:, 1:2]))
        pv = torch.where(at_end, fc[:, 5:6], torch.addcmul(fc[:, 2:3], Jf, fc[:, 3:4]))
        if int(ic[:, 0].min()) == 0:
            at_origin = J == 0
            pu = torch.where(at_origin, fc[:, 10:11], pu)
            pv = torch.where(at_origin, fc[:, 11:12], pv)
        U = torch.floor(pu)
        V = torch.floor(pv)
        uv = torch.addcmul(U * fc[:, 7:8], V, fc[:, 8:9])
        base = torch.addcmul(fc[:, 9:10], fc[:, 6:7], torch.minimum(Jf, (n1 - 1).to(torch.float64)))
        mask.index_fill_(0, (base + uv).view(-1).long(), True)
        visits += J.numel()
        if L > 1:
            mask.index_fill_(0, (base[:, :-1] + uv[:, 1:]).reshape(-1).long(), True)
            visits += J.numel() - J.shape[0]
            # corner voxels: both other keys change inside the slab; the one crossed first decides which
            both = ((U[:, 1:] != U[:, :-1]) & (V[:, 1:] != V[:, :-1])).view(-1).nonzero().squeeze(1)
            if both.numel():
                here = both + torch.div(both, L - 1, rounding_mode="floor")  # flat index into (R,L)
                row = torch.div(here, L, rounding_mode="floor")
                take = lambda x, i: x.reshape(-1).index_select(0, i)  # noqa: E731
                U0, U1, V0, V1 = take(U, here), take(U, here + 1), take(V, here), take(V, here + 1)
                pu0, pu1, pv0, pv1 = take(pu, here), take(pu, here + 1), take(pv, here), take(pv, here + 1)
                lam_u = (torch.maximum(U0, U1) - pu0) / (pu1 - pu0)
                lam_v = (torch.maximum(V0, V1) - pv0) / (pv1 - pv0)
                u_first = lam_u < lam_v
                st_u, st_v = fc[:, 7].index_select(0, row), fc[:, 8].index_select(0, row)
                corner = torch.where(u_first, U1, U0) * st_u + torch.where(u_first, V0, V1) * st_v
                mask.index_fill_(0, (take(base, here) + corner).long(), True)
                visits += both.numel()
    return visits


def mark_rays(mask: Tensor, a: Tensor, b: Tensor, ka: Tensor, kb: Tensor, lo: Tensor, strides: Tensor,
              first_slab: Tensor | None = None) -> int:
    """_mark_rays_fast's marks: by the compiled loop (ray_kernels) on the CPU, by the tensor version elsewhere."""
    if mask.device.type != "cpu":
        return _mark_rays_fast(mask, a, b, ka, kb, lo, strides, first_slab)
    from semmap.geometry.ray_kernels import mark_rays as kernel

    first = torch.zeros(b.shape[0], dtype=torch.int64) if first_slab is None else first_slab.to(torch.int64)
    return int(kernel(mask.numpy(), a.to(torch.float64).contiguous().numpy(), b.to(torch.float64).contiguous().numpy(),
                      ka.to(torch.int64).contiguous().numpy(), kb.to(torch.int64).contiguous().numpy(),
                      lo.to(torch.int64).contiguous().numpy(), strides.to(torch.int64).contiguous().numpy(),
                      first.contiguous().numpy()))


@functools.cache
def warm_up() -> None:
    """Load (or compile, the first time on a machine) the compiled ray loop now, so that no timed call pays it."""
    a = torch.tensor([0.5, 0.5, 0.5], dtype=torch.float64)
    b = torch.tensor([[3.5, 1.5, 0.5]], dtype=torch.float64)
    ka, kb = torch.floor(a).long(), torch.floor(b).long()
    strides, cells = _box_strides(ka, kb[0])
    mark_rays(torch.zeros(cells, dtype=torch.bool), a, b, ka, kb, ka, strides)

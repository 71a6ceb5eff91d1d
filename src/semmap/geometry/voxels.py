"""Voxel keys as OctoMap computes them, packed 64-bit keys, a vectorised hash table, and ray traversal.

Keys follow OctoMap exactly (16-bit tree): key = floor(coord / resolution) + 32768 per axis, computed from the
float32 coordinate in double precision (OctoMap stores points as float32). A voxel's centre is
(key - 32768 + 0.5) * resolution.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.errors import SemmapError

TREE_DEPTH = 16
TREE_MAX_VAL = 1 << (TREE_DEPTH - 1)  # 32768
KEY_LIMIT = 1 << TREE_DEPTH  # keys are 0 .. 65535
EMPTY = -1  # marks a free hash slot; packed keys are never negative
RANK_TABLE_CELLS = 1 << 24  # larger scan boxes find their voxels by binary search
_HASH_MULT = -7046029254386353131  # 0x9E3779B97F4A7C15 as a signed int64 (Fibonacci hashing)


class OutsideTreeError(SemmapError, ValueError):
    """A sensor origin beyond the 16-bit octree at the map's resolution."""


# -- keys ---------------------------------------------------------------------------------------------------------
def scaled_coords(points: Tensor, resolution: float) -> Tensor:
    """Points (N,3) metres -> (N,3) float64 in voxel units, from their float32 values as OctoMap does."""
    return points.to(torch.float32).to(torch.float64) * (1.0 / resolution)


def coords_to_keys(points: Tensor, resolution: float) -> Tensor:
    """Points (N,3) metres -> OctoMap keys (N,3) int64 (may lie outside 0..65535; see keys_in_range)."""
    return torch.floor(scaled_coords(points, resolution)).to(torch.int64) + TREE_MAX_VAL


def keys_in_range(keys: Tensor) -> Tensor:
    """(N,3) int keys -> (N,) bool: inside the 16-bit tree."""
    return ((keys >= 0) & (keys < KEY_LIMIT)).all(dim=-1)


def keys_to_coords(keys: Tensor, resolution: float) -> Tensor:
    """Keys (N,3) -> voxel centres (N,3) float64 metres."""
    return (keys.to(torch.float64) - TREE_MAX_VAL + 0.5) * resolution


def pack_keys(keys: Tensor) -> Tensor:
    """Keys (N,3) in 0..65535 -> (N,) int64 codes kx<<32 | ky<<16 | kz (lexicographic order is kept)."""
    keys = keys.to(torch.int64)
    return (keys[..., 0] << 32) | (keys[..., 1] << 16) | keys[..., 2]


def unpack_keys(codes: Tensor) -> Tensor:
    """(N,) int64 codes -> keys (N,3) int64."""
    return torch.stack([(codes >> 32) & 0xFFFF, (codes >> 16) & 0xFFFF, codes & 0xFFFF], dim=-1)


# -- hash table ---------------------------------------------------------------------------------------------------
def hash_slots(codes: Tensor, bits: int) -> Tensor:
    """(N,) int64 codes -> home slots (N,) in 0 .. 2**bits - 1 (multiplicative hashing, top bits)."""
    return ((codes * _HASH_MULT) >> (64 - bits)) & ((1 << bits) - 1)


class VoxelHashTable:
    """Open-addressing hash table (linear probing) from packed voxel keys to dense indices 0..n-1.

    Whole batches are looked up and inserted at once with tensor operations; the dense index lets the caller
    keep per-voxel data in compact arrays. Keys are never removed.
    """

    def __init__(self, capacity: int = 1 << 16, device=None, max_load: float = 0.5):
        bits = max(4, math.ceil(math.log2(max(int(capacity), 16))))
        self.device = torch.device(device) if device is not None else torch.device("cpu")
        self.max_load = float(max_load)
        self._alloc(bits)
        self.codes = torch.empty(0, dtype=torch.int64, device=self.device)  # dense: index -> code

    def _alloc(self, bits: int) -> None:
        self.bits = bits
        self.slot_code = torch.full((1 << bits,), EMPTY, dtype=torch.int64, device=self.device)
        self.slot_index = torch.full((1 << bits,), -1, dtype=torch.int32, device=self.device)

    def __len__(self) -> int:
        return int(self.codes.numel())

    @property
    def capacity(self) -> int:
        return 1 << self.bits

    def nbytes(self) -> int:
        return self.slot_code.numel() * 8 + self.slot_index.numel() * 4 + self.codes.numel() * 8

    def _probe(self, codes: Tensor, insert: bool, given: Tensor | None = None) -> Tensor:
        """Indices (N,) of unique codes; new codes get fresh indices when insert (or `given` ones), else -1."""
        out = torch.full(codes.shape, -1, dtype=torch.int64, device=self.device)
        pending = torch.arange(codes.numel(), device=self.device)
        slot = hash_slots(codes, self.bits)
        mask = self.capacity - 1
        new_codes = []
        n = len(self)
        while pending.numel():
            want = codes[pending]
            here = self.slot_code[slot]
            done = here == want
            if done.any():
                out[pending[done]] = self.slot_index[slot[done]].long()
            empty = here == EMPTY
            if insert:
                if empty.any():
                    e_idx = empty.nonzero().squeeze(1)
                    claim_slot, claim_code = slot[e_idx], want[e_idx]
                    self.slot_code[claim_slot] = claim_code  # keys racing for one slot: one of them wins
                    won = self.slot_code[claim_slot] == claim_code
                    won_slot = claim_slot[won]
                    fresh = torch.arange(n, n + won_slot.numel(), device=self.device) if given is None else \
                        given[pending[e_idx[won]]]
                    self.slot_index[won_slot] = fresh.to(torch.int32)
                    out[pending[e_idx[won]]] = fresh
                    new_codes.append(claim_code[won])
                    n += won_slot.numel()
                    done[e_idx[won]] = True
                advance = ~done & ~empty  # losers of a race re-read their slot, now taken
            else:
                done = done | empty  # absent: stays -1
                advance = ~done
            keep = ~done
            slot = torch.where(advance, (slot + 1) & mask, slot)[keep]
            pending = pending[keep]
        if new_codes and given is None:
            self.codes = torch.cat([self.codes] + new_codes)
        return out

    @classmethod
    def from_codes(cls, codes: Tensor, device=None, max_load: float = 0.5) -> "VoxelHashTable":
        """A table holding `codes` (unique) at dense indices 0..n-1 in their order."""
        table = cls(max(16, int(codes.numel() / max_load) + 1), device, max_load)
        table.codes = codes.to(table.device, torch.int64)
        if codes.numel():
            table._probe(table.codes, insert=True, given=torch.arange(codes.numel(), device=table.device))
        return table

    def lookup(self, codes: Tensor) -> Tensor:
        """Dense indices (N,) of codes (any, duplicates allowed), -1 where absent."""
        return self._probe(codes.to(self.device, torch.int64), insert=False)

    def insert(self, codes: Tensor) -> Tensor:
        """Dense indices (N,) of unique codes, adding the new ones (indices len(self) ..)."""
        codes = codes.to(self.device, torch.int64)
        needed = len(self) + codes.numel()
        if needed > self.max_load * self.capacity:
            self._rehash(needed)
        return self._probe(codes, insert=True)

    def _rehash(self, needed: int) -> None:
        bits = self.bits
        while needed > self.max_load * (1 << bits):
            bits += 1
        self._alloc(bits)
        if self.codes.numel():  # every code keeps its dense index
            self._probe(self.codes, insert=True, given=torch.arange(self.codes.numel(), device=self.device))


# -- ray traversal ------------------------------------------------------------------------------------------------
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
            steps += _mark_rays_fast(mask, a, br, ka, kbr, lo, strides, first)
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


def ray_keys_reference(origin, end, resolution: float) -> list[tuple[int, int, int]]:
    """OctoMap's computeRayKeys (3D DDA of Amanatides & Woo) in plain Python, for tests: the keys from the
    origin's voxel up to, not including, the end's voxel; [] when both lie in the same voxel."""
    import numpy as np

    o = np.asarray(origin, dtype=np.float32).astype(np.float64)
    e = np.asarray(end, dtype=np.float32).astype(np.float64)
    rf = 1.0 / resolution
    k_o = [int(math.floor(v * rf)) + TREE_MAX_VAL for v in o]
    k_e = [int(math.floor(v * rf)) + TREE_MAX_VAL for v in e]
    if k_o == k_e:
        return []
    ray = [tuple(k_o)]
    direction = (np.asarray(end, np.float32) - np.asarray(origin, np.float32)).astype(np.float32)
    squares = direction * direction  # octomath: the squared norm summed in float, its root in double
    length = np.float32(math.sqrt(float(np.float32(np.float32(squares[0] + squares[1]) + squares[2]))))
    direction = (direction / length).astype(np.float32).astype(np.float64)
    step, t_max, t_delta = [0, 0, 0], [0.0] * 3, [0.0] * 3
    current = list(k_o)
    for i in range(3):
        if direction[i] > 0:
            step[i] = 1
        elif direction[i] < 0:
            step[i] = -1
        if step[i]:
            border = (current[i] - TREE_MAX_VAL + 0.5) * resolution
            border += float(np.float32(step[i] * resolution * 0.5))
            t_max[i] = (border - o[i]) / direction[i]
            t_delta[i] = resolution / abs(direction[i])
        else:
            t_max[i] = t_delta[i] = float("inf")
    while True:
        if t_max[0] < t_max[1]:
            dim = 0 if t_max[0] < t_max[2] else 2
        else:
            dim = 1 if t_max[1] < t_max[2] else 2
        current[dim] += step[dim]
        t_max[dim] += t_delta[dim]
        if current == k_e:
            break
        if min(t_max) > float(length):
            break
        ray.append(tuple(current))
    return ray

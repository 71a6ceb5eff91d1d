"""Permutohedral lattice (Adams et al. 2010) built exactly as pydensecrf builds it: a fast approximate Gaussian.

The filter of N points with features f (N,d) (already divided by the kernel widths) is
    out_i = alpha * sum_r w_ir * blur(splat(v))[o_ir],   splat(v)[p] = sum_{(i,r): o_ir = p} w_ir v_i,
with o_ir the d+1 lattice points of the simplex around point i, w_ir its barycentric weights, blur the
[0.5, 1, 0.5] stencil along each of the d+1 lattice axes in turn and alpha = 1 / (1 + 2^-d). Like pydensecrf it
approximates sum_j exp(-|f_i - f_j|^2 / 2) v_j, the point itself included.

Lattice points are named by one int64 code of their d integer coordinates (mixed radix), so finding them is a
unique over int64 codes, and a point's blur neighbours are its code +- constants (found by binary search).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.errors import ConfigError
from semmap.refine import lattice_kernels

_MAX_CODE = 2**62


@dataclass(frozen=True)
class Lattice:
    """The lattice of N points with d features and M lattice points; index 0 is an empty point (value 0).

    offsets (N,d+1) int32 in 1..M, weights (N,d+1) float: simplex vertices and barycentric weights per point.
    blur_index (d+1,3(M+1)) int32: per axis, each lattice point, then its two neighbours along the axis (0 =
    none), so that the blur along an axis is one weighted gather with blur_weights (1, 1/2, 1/2) in bags of 3.
    The splat's grouping (found on first use): splat_order (N*(d+1),) int32, the entries of offsets.flatten()
    grouped by lattice point; splat_points (int32) the point of each; splat_bags (M+1,) int32: where each lattice
    point's group starts.
    """

    offsets: Tensor
    weights: Tensor
    blur_index: Tensor
    blur_bags: Tensor
    blur_weights: Tensor

    @property
    def dim(self) -> int:
        return self.offsets.shape[1] - 1

    @property
    def num_points(self) -> int:
        return self.blur_bags.shape[0] - 2

    @property
    def alpha(self) -> float:
        """The lattice's constant output scale, 1 / (1 + 2^-d)."""
        return 1.0 / (1.0 + 2.0 ** (-self.dim))

    @cached_property
    def _grouping(self) -> tuple[Tensor, Tensor]:
        return group_points(self.offsets.reshape(-1), self.num_points)

    @property
    def splat_order(self) -> Tensor:
        return self._grouping[0]

    @cached_property
    def splat_points(self) -> Tensor:
        return torch.div(self.splat_order, self.dim + 1, rounding_mode="floor")

    @property
    def splat_bags(self) -> Tensor:
        return self._grouping[1]


def _unique(codes: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Sorted unique codes (U,), the inverse (K,) and one position (U,) of each code in `codes`; runs of equal
    neighbours are collapsed first (cheap)."""
    start = torch.ones_like(codes, dtype=torch.bool)
    start[1:] = codes[1:] != codes[:-1]
    where = start.nonzero()[:, 0]
    found, run_inverse = torch.unique(codes[where], sorted=False, return_inverse=True)
    ordered, order = found.sort()
    rank = torch.empty_like(order)
    rank[order] = torch.arange(order.numel(), device=codes.device)
    run_inverse = rank[run_inverse]
    position = torch.empty_like(order).scatter_(0, run_inverse, where)
    return ordered, run_inverse[start.cumsum(0) - 1], position


def elevation_matrix(d: int, device=None) -> Tensor:
    """(d+1,d) E with E @ f the point f (d,) on the lattice's hyperplane, scaled for a unit-variance Gaussian:
    with c_m = f_m sqrt(2/3) (d+1) / sqrt((m+1)(m+2)), row 0 is sum_m c_m, row j is sum_{m>=j} c_m - j c_{j-1}."""
    scale = [math.sqrt(2.0 / 3.0) * (d + 1) / math.sqrt((m + 1) * (m + 2)) for m in range(d)]
    E = torch.zeros(d + 1, d, dtype=torch.float64)
    for j in range(d + 1):
        for m in range(j, d):
            E[j, m] = scale[m]
        if j > 0:
            E[j, j - 1] = -j * scale[j - 1]
    return E.to(torch.float32).to(device)


def simplices(features: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Features (N,d) -> the enclosing simplex of each point, channels first: rem0 (d+1,N) float (its 0-coloured
    vertex, multiples of d+1), rank (d+1,N) float (the order of the coordinates), barycentric weights (d+1,N)."""
    N, d = features.shape
    dev = features.device
    elevated = elevation_matrix(d, dev) @ features.to(torch.float32).t()  # (d+1,N)
    down = 1.0 / (d + 1)
    v = torch.round(elevated * down)  # the closest 0-coloured lattice point (half to even, as pydensecrf's SSE)
    rem0 = v * (d + 1)
    diff = elevated - rem0
    # rank[i] = #{j > i: diff_j > diff_i} + #{j < i: diff_j >= diff_i}  (pydensecrf's order for ties)
    rank = torch.zeros(d + 1, N, dtype=torch.int8, device=dev)
    for a in range(d):
        for b in range(a + 1, d + 1):
            c = diff[a] < diff[b]
            rank[a] += c
            rank[b] += ~c
    rank = rank.to(torch.float32) + v.sum(0)
    # back onto the plane: ranks outside 0..d wrap around, moving rem0 by d+1 the other way
    wrap = torch.floor(rank * down) * (d + 1)
    rank -= wrap
    rem0 -= wrap
    diff += wrap
    # barycentric weights (p.10 of Adams et al.): b[d - rank_i] += v_i, b[d - rank_i + 1] -= v_i, with
    # v = diff / (d+1); d - rank is a permutation, so place v once and take differences
    placed = torch.empty(d + 1, N, device=dev).scatter_(0, (d - rank).long(), diff * down)
    bary = torch.empty(d + 1, N, device=dev)
    bary[1:] = placed[1:] - placed[:-1]
    bary[0] = 1.0 + placed[0] - placed[d]
    return rem0, rank, bary


def build_lattice(features: Tensor, row: int = 0) -> Lattice:
    """Embed points with features (N,d) float32 (divided by the kernel widths) in the permutohedral lattice:
    compiled loops on the CPU (lattice_kernels), tensor operations elsewhere; the same lattice either way.
    row: the image width when the points are pixels in row-major order (0 if not; it only saves work)."""
    if features.device.type == "cpu":
        return _build_lattice_compiled(features, row)
    return build_lattice_tensors(features)


def _code_radix(corner_lo: Tensor, corner_hi: Tensor, d: int) -> tuple[Tensor, list[int]]:
    """lo (d,) int64 and strides of the mixed-radix codes of lattice points whose 0-coloured vertices lie in
    [corner_lo, corner_hi]: vertices stay within 2d of them and so do their blur neighbours."""
    lo = corner_lo - 2 * d - 1
    span = corner_hi - lo + 2 * d + 2
    strides = [1] * d
    for i in range(d - 2, -1, -1):
        strides[i] = strides[i + 1] * int(span[i + 1])
    if strides[0] * int(span[0]) * (d + 1) ** d >= _MAX_CODE:
        raise ConfigError(f"the CRF lattice of these {d}-D features is too large to index in 64 bits: the kernel "
                          "widths (crf.*_sxy, crf.bilateral_srgb) are too small for the image")
    return lo, strides


def _blur_steps(strides: list[int], d: int) -> list[int]:
    """Per lattice axis, the code difference to a point's neighbours along it (key - 1, except key + d on it)."""
    total = sum(strides)
    return [total - ((d + 1) * strides[axis] if axis < d else 0) for axis in range(d + 1)]


def _assemble(offsets: Tensor, weights: Tensor, blur_index: Tensor) -> Lattice:
    """The Lattice of offsets (N,d+1) int32, weights (N,d+1) float32 and blur_index (d+1,M+1,3) int32."""
    d = offsets.shape[1] - 1
    M = blur_index.shape[1] - 1
    dev = offsets.device
    blur_bags = torch.arange(0, 3 * (M + 1) + 1, 3, dtype=torch.int32, device=dev)
    blur_weights = torch.tensor([1.0, 0.5, 0.5], device=dev).repeat(M + 1)
    return Lattice(offsets, weights, blur_index.reshape(d + 1, -1), blur_bags, blur_weights)


def group_points(flat: Tensor, num_points: int) -> tuple[Tensor, Tensor]:
    """Entries flat (K,) int32 of lattice points 1..num_points grouped by point: a stable order (K,) int32 and
    bags (num_points+1,) int32, where each point's group starts."""
    if flat.device.type == "cpu":
        order, bags = lattice_kernels.group_by_point(flat.numpy(), num_points)
        return torch.from_numpy(order), torch.from_numpy(bags)
    order = torch.sort(flat, stable=True).indices.to(torch.int32)
    bags = torch.zeros(num_points + 1, dtype=torch.int32, device=flat.device)
    bags[1:] = torch.bincount(flat, minlength=num_points + 1)[:-1].cumsum(0)
    return order, bags


def _build_lattice_compiled(features: Tensor, row: int) -> Lattice:
    N, d = features.shape
    rem0, rank, bary, lo, hi = lattice_kernels.simplices(np.ascontiguousarray(features.numpy(), dtype=np.float32),
                                                             lattice_kernels.elevation_scale(d))
    lo, strides = _code_radix(torch.from_numpy(lo), torch.from_numpy(hi), d)
    capacity = 1 << 16
    while True:
        offsets, codes, keys, values = lattice_kernels.vertices(rem0, rank, lo.numpy(), tuple(strides), capacity,
                                                                 row)
        if offsets.shape[0] == N:
            break
        capacity *= 4
    blur_index = lattice_kernels.blur_neighbours(codes, keys, values, np.array(_blur_steps(strides, d)))
    return _assemble(torch.from_numpy(offsets), torch.from_numpy(bary), torch.from_numpy(blur_index))


def build_lattice_tensors(features: Tensor) -> Lattice:
    """build_lattice as tensor operations (any device): lattice points numbered in the order of their codes."""
    N, d = features.shape
    dev = features.device
    rem0, rank, weights = simplices(features)
    # codes: coordinate i of a lattice point contributes (k_i - lo_i) * stride_i; vertices stay within 2d of
    # rem0 and so do their blur neighbours, so the bounds below hold them all
    corner = rem0[:d].long()
    lo, strides = _code_radix(corner.amin(1), corner.amax(1), d)
    stride = torch.tensor(strides, dtype=torch.int64, device=dev)
    base = ((corner - lo[:, None]) * stride[:, None]).sum(0)  # (N,) code of each point's 0-coloured vertex
    irank = rank.long()
    rank_code = (irank[:d] * torch.tensor([(d + 1) ** i for i in range(d)], device=dev)[:, None]).sum(0)
    s_codes, s_inverse, rep = _unique(base * (d + 1) ** d + rank_code)  # one code per distinct simplex
    S = s_codes.shape[0]
    s_base, s_rank = base.index_select(0, rep), irank[:d].index_select(1, rep)  # (S,), (d,S)
    # vertex r: k_i = rem0_i + canonical[r, rank_i], canonical[r, k] = r - (d+1) [k > d - r]
    total = int(stride.sum())
    vertex = torch.empty(S, d + 1, dtype=torch.int64, device=dev)
    for r in range(d + 1):
        wrapped = ((s_rank > d - r).long() * stride[:, None]).sum(0)
        vertex[:, r] = s_base + r * total - (d + 1) * wrapped
    codes, v_inverse, _ = _unique(vertex.reshape(-1))
    M = codes.shape[0]
    vertex_point = (v_inverse.view(S, d + 1) + 1).to(torch.int32)  # (S,d+1), 1-based
    offsets = vertex_point[s_inverse]  # (N,d+1)
    blur_index = torch.zeros(d + 1, M + 1, 3, dtype=torch.int32, device=dev)
    blur_index[:, :, 0] = torch.arange(M + 1, dtype=torch.int32, device=dev)
    for axis, step in enumerate(_blur_steps(strides, d)):
        for side, code in enumerate((codes - step, codes + step)):
            pos = torch.searchsorted(codes, code).clamp_(max=M - 1)
            blur_index[axis, 1:, side + 1] = torch.where(codes[pos] == code, pos + 1, 0).to(torch.int32)
    return _assemble(offsets, weights.t().contiguous(), blur_index)


def restrict(lattice: Lattice, points: Tensor) -> Lattice:
    """The lattice of a subset of its points (indices (n,) int64): the same lattice points and blur, with the
    subset's simplices and splat order (points numbered 0..n-1 in the order given)."""
    return Lattice(lattice.offsets.index_select(0, points), lattice.weights.index_select(0, points),
                   lattice.blur_index, lattice.blur_bags, lattice.blur_weights)


def splat_weights(lattice: Lattice, scale: Tensor | None = None) -> Tensor:
    """Per-entry weights (N*(d+1),) in splat order: barycentric weight (times scale (N,) if given)."""
    w = lattice.weights if scale is None else lattice.weights * scale[:, None]
    return w.reshape(-1)[lattice.splat_order.long()]


def splat(lattice: Lattice, values: Tensor, weights: Tensor | None = None) -> Tensor:
    """values (N,C) -> lattice values (M+1,C), row 0 zero. weights: from splat_weights (default unscaled)."""
    if weights is None:
        weights = splat_weights(lattice)
    return F.embedding_bag(lattice.splat_points, values, lattice.splat_bags, mode="sum", per_sample_weights=weights)


def blur(lattice: Lattice, values: Tensor) -> Tensor:
    """[0.5, 1, 0.5] along each lattice axis in turn. values (M+1,C), row 0 the empty point (stays 0)."""
    for axis in range(lattice.dim + 1):
        values = F.embedding_bag(lattice.blur_index[axis], values, lattice.blur_bags, mode="sum",
                                 per_sample_weights=lattice.blur_weights, include_last_offset=True)
    return values


def slice_(lattice: Lattice, values: Tensor, scale: Tensor | None = None) -> Tensor:
    """Lattice values (M+1,C) -> alpha * scale (N,) * interpolated values at the points (N,C)."""
    weights = lattice.weights * lattice.alpha
    if scale is not None:
        weights = weights * scale[:, None]
    N, k = lattice.offsets.shape
    bags = torch.arange(0, N * k + 1, k, dtype=lattice.offsets.dtype, device=values.device)
    return F.embedding_bag(lattice.offsets.reshape(-1), values, bags, mode="sum",
                           per_sample_weights=weights.reshape(-1), include_last_offset=True)


def gaussian_filter(lattice: Lattice, values: Tensor) -> Tensor:
    """The lattice's approximation of sum_j exp(-|f_i - f_j|^2 / 2) v_j, self included. values (N,C) -> (N,C)."""
    return slice_(lattice, blur(lattice, splat(lattice, values)))

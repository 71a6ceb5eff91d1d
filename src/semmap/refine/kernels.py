"""Dense-CRF pairwise kernels on the permutohedral lattice, normalised as pydensecrf's NORMALIZE_SYMMETRIC."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.refine.lattice import Lattice, blur, build_lattice, restrict, slice_, splat, splat_weights


def spatial_features(height: int, width: int, sxy: float, device=None) -> Tensor:
    """(H*W, 2) pixel features (x / sxy, y / sxy), row-major, x the column."""
    ys, xs = torch.meshgrid(torch.arange(height, dtype=torch.float32, device=device),
                            torch.arange(width, dtype=torch.float32, device=device), indexing="ij")
    return torch.stack([xs.reshape(-1) / sxy, ys.reshape(-1) / sxy], 1)


def bilateral_features(rgb: Tensor, sxy: float, srgb: float) -> Tensor:
    """rgb (H,W,3) uint8 -> (H*W, 5) pixel features (x / sxy, y / sxy, r / srgb, g / srgb, b / srgb)."""
    height, width, _ = rgb.shape
    colour = rgb.reshape(-1, 3).to(torch.float32) / srgb
    return torch.cat([spatial_features(height, width, sxy, rgb.device), colour], 1)


@dataclass(frozen=True)
class DenseKernel:
    """k(i,j) ~ exp(-|f_i - f_j|^2 / 2) normalised symmetrically: K~ = D^-1/2 K D^-1/2 with D = K 1."""

    lattice: Lattice
    norm: Tensor  # (N,) 1 / sqrt(K 1 + 1e-20)
    splat_weights: Tensor  # (N*(d+1),) barycentric weight * norm, as splat() takes them

    def lattice_values(self, q: Tensor) -> Tensor:
        """Splat of norm * q (N,C), blurred: (M+1,C)."""
        return blur(self.lattice, splat(self.lattice, q, self.splat_weights))

    def slice_weights(self, weight: float) -> Tensor:
        """(N,d+1) weights that slice lattice values into weight * K~ q."""
        return self.lattice.weights * (self.norm * (self.lattice.alpha * weight))[:, None]

    def apply(self, q: Tensor, weight: float) -> Tensor:
        """weight * K~ q for q (N,C) -> (N,C): the message of a Potts term with this weight."""
        return Messages([(self, weight)])(q)


def dense_kernel(features: Tensor, row: int = 0) -> DenseKernel:
    """The normalised kernel over points with features (N,d), already divided by the kernel widths (row: the
    image width when they are pixels in row-major order, see build_lattice)."""
    lattice = build_lattice(features, row)
    # splat of ones: each lattice point's total barycentric weight
    ones = torch.bincount(lattice.offsets.reshape(-1), lattice.weights.reshape(-1), minlength=lattice.num_points + 1)
    norm = (slice_(lattice, blur(lattice, ones.to(torch.float32)[:, None]))[:, 0] + 1e-20).rsqrt()
    return DenseKernel(lattice, norm, splat_weights(lattice, norm))


class Messages:
    """sum_k w_k K~_k q for several kernels at once: their lattices side by side in one table, so that each
    iteration is one splat, one blur gather per lattice axis (identity for lattices with fewer axes) and one
    slice, whatever the number of kernels. The table's rows: each kernel's lattice points, its row 0 first."""

    def __init__(self, kernels: list[tuple[DenseKernel, float]]):
        lattices = [kernel.lattice for kernel, _ in kernels]
        rows = [0]
        for lat in lattices:
            rows.append(rows[-1] + lat.num_points + 1)
        entries = [0]
        for lat in lattices:
            entries.append(entries[-1] + lat.splat_points.numel())
        self.kernels = [kernel for kernel, _ in kernels]
        self.rows = rows[:-1]  # each kernel's first row in the joint table
        self.splat_index = torch.cat([lat.splat_points for lat in lattices])
        self.splat_bags = torch.cat([lat.splat_bags + e for lat, e in zip(lattices, entries)])
        self.splat_weights = torch.cat([kernel.splat_weights for kernel, _ in kernels])
        self.blur = []  # per axis: (index, weights, bag starts) over the joint table
        dev = self.splat_index.device
        for axis in range(max(lat.dim for lat in lattices) + 1):
            index, weights, starts = [], [], []
            entries = 0
            for lat, r in zip(lattices, rows):
                points = lat.num_points + 1
                if axis <= lat.dim:  # bags of 3: the point and its two neighbours along the axis
                    index.append(lat.blur_index[axis] + r)
                    weights.append(lat.blur_weights)
                    starts.append(torch.arange(entries, entries + 3 * points, 3, dtype=torch.int32, device=dev))
                    entries += 3 * points
                else:  # this lattice has no such axis: bags of 1 that keep its values
                    index.append(torch.arange(r, r + points, dtype=torch.int32, device=dev))
                    weights.append(torch.ones(points, device=dev))
                    starts.append(torch.arange(entries, entries + points, dtype=torch.int32, device=dev))
                    entries += points
            starts.append(torch.tensor([entries], dtype=torch.int32, device=dev))
            self.blur.append((torch.cat(index), torch.cat(weights), torch.cat(starts)))
        offsets = torch.cat([kernel.lattice.offsets + r for (kernel, _), r in zip(kernels, rows)], 1)
        self.index = offsets.reshape(-1)  # flat, with explicit bag starts: faster than a 2-D input
        self.bags = torch.arange(0, offsets.numel() + 1, offsets.shape[1], dtype=offsets.dtype, device=offsets.device)
        self.weights = torch.cat([kernel.slice_weights(weight) for kernel, weight in kernels], 1).reshape(-1)

    def blurred(self, q: Tensor) -> Tensor:
        """The joint table (rows, C) of every kernel's splat of norm * q (N,C), blurred."""
        table = F.embedding_bag(self.splat_index, q, self.splat_bags, mode="sum", per_sample_weights=self.splat_weights)
        for index, weights, starts in self.blur:
            table = F.embedding_bag(index, table, starts, mode="sum", per_sample_weights=weights,
                                    include_last_offset=True)
        return table

    def __call__(self, q: Tensor) -> Tensor:
        return F.embedding_bag(self.index, self.blurred(q), self.bags, mode="sum", per_sample_weights=self.weights,
                               include_last_offset=True)


@dataclass(frozen=True)
class SubsetKernel:
    """The normalised kernel of a subset of the points (their lattice values splatted from the subset alone),
    in the lattice of all points, so that the subset's messages can be sliced at every point."""

    kernel: DenseKernel  # over the subset
    lattice: Lattice  # over all points
    ones: Tensor  # (M+1,) the blurred splat of the subset's ones: K 1 at a point is alpha * its slice

    def norm(self) -> Tensor:
        """(N,) 1 / sqrt(K 1 + 1e-20) at every point."""
        return (slice_(self.lattice, self.ones[:, None])[:, 0] + 1e-20).rsqrt()


def subset_kernel(features: Tensor, points: Tensor, row: int = 0) -> SubsetKernel:
    """The kernel of points (n,) int64 of all points with features (N,d), in the lattice of all of them."""
    lattice = build_lattice(features, row)
    sub = restrict(lattice, points)
    ones = torch.bincount(sub.offsets.reshape(-1), sub.weights.reshape(-1), minlength=lattice.num_points + 1)
    ones = blur(lattice, ones.to(torch.float32)[:, None])[:, 0]
    sub_norm = (slice_(sub, ones[:, None])[:, 0] + 1e-20).rsqrt()
    return SubsetKernel(DenseKernel(sub, sub_norm, splat_weights(sub, sub_norm)), lattice, ones)


class FinalMessages:
    """The last mean-field step's messages at every pixel from a coarse q (n,C) on every f-th pixel of every f-th
    row, through the coarse iterations' Messages table: the bilateral kernel sliced at each pixel's own position
    and colour, plus the spatial kernel sliced at the coarse pixel whose f x f block holds the pixel.

    The gather plan, per pixel its bilateral entries then its spatial ones, is built by one compiled loop on the
    CPU (lattice_kernels.final_plan) and by tensor operations elsewhere (plan_tensors).
    """

    def __init__(self, messages: Messages, size: tuple[int, int], step: int, bilateral: SubsetKernel | None = None,
                 bilateral_weight: float = 0.0, spatial: DenseKernel | None = None, spatial_weight: float = 0.0):
        self.messages = messages
        rows = dict(zip([id(k) for k in messages.kernels], messages.rows))
        b = (bilateral, bilateral_weight, rows[id(bilateral.kernel)] if bilateral is not None else 0)
        sp = (spatial, spatial_weight, rows[id(spatial)] if spatial is not None else 0)
        dev = messages.splat_index.device
        if dev.type == "cpu":
            index, weights = plan_compiled(size, step, b, sp)
        else:
            index, weights = plan_tensors(size, step, b, sp)
        self.index = index.reshape(-1)
        self.weights = weights.reshape(-1)
        self.bags = torch.arange(0, index.numel() + 1, index.shape[1], dtype=index.dtype, device=dev)

    def __call__(self, q: Tensor) -> Tensor:
        """q (n,C) on the coarse pixels -> messages (N,C) at every pixel."""
        return F.embedding_bag(self.index, self.messages.blurred(q), self.bags, mode="sum",
                               per_sample_weights=self.weights, include_last_offset=True)


def _blocks(size: tuple[int, int], step: int, device) -> Tensor:
    """(H*W,) int64: the coarse pixel (on every step-th row and column) of each pixel's step x step block."""
    H, W = size
    ys = torch.arange(H, device=device) // step
    xs = torch.arange(W, device=device) // step
    return (ys[:, None] * (-(-W // step)) + xs[None]).reshape(-1)


def plan_tensors(size, step, bilateral, spatial) -> tuple[Tensor, Tensor]:
    """FinalMessages' gather plan, index (N,k) int32 into the Messages table and weights (N,k), as tensor ops.
    bilateral and spatial: (kernel or None, Potts weight, first row in the table)."""
    parts, weights = [], []
    kernel, weight, row = bilateral
    if kernel is not None:
        lat = kernel.lattice
        parts.append(lat.offsets + row)
        weights.append(lat.weights * (kernel.norm() * (lat.alpha * weight))[:, None])
    kernel, weight, row = spatial
    if kernel is not None:
        block = _blocks(size, step, kernel.norm.device)
        parts.append((kernel.lattice.offsets + row).index_select(0, block))
        weights.append(kernel.slice_weights(weight).index_select(0, block))
    return torch.cat(parts, 1).to(torch.int32), torch.cat(weights, 1)


def plan_compiled(size, step, bilateral, spatial) -> tuple[Tensor, Tensor]:
    """plan_tensors in one compiled pass (CPU)."""
    from semmap.refine.lattice_kernels import final_plan

    H, W = size
    kernel, weight, b_row = bilateral
    if kernel is not None:
        lat = kernel.lattice
        b_off, b_w, b_ones, b_alpha = lat.offsets.numpy(), lat.weights.numpy(), kernel.ones.numpy(), lat.alpha
    else:
        b_off, b_w, b_ones, b_alpha, weight = (np.zeros((H * W, 0), np.int32), np.zeros((H * W, 0), np.float32),
                                               np.zeros(1, np.float32), 1.0, 0.0)
    s_kernel, s_weight, s_row = spatial
    if s_kernel is not None:
        s_off, s_w = s_kernel.lattice.offsets.numpy(), s_kernel.slice_weights(s_weight).numpy()
    else:
        s_off, s_w = np.zeros((1, 0), np.int32), np.zeros((1, 0), np.float32)
    index, weights = final_plan(H, W, step, b_off, b_w, b_ones, np.float32(b_alpha), np.float32(weight), b_row,
                                np.ascontiguousarray(s_off), np.ascontiguousarray(s_w), s_row)
    return torch.from_numpy(index), torch.from_numpy(weights)

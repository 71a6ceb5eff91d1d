"""Dense-CRF pairwise kernels on the permutohedral lattice, normalised as pydensecrf's NORMALIZE_SYMMETRIC."""

from __future__ import annotations

from dataclasses import dataclass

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
    slice, whatever the number of kernels."""

    def __init__(self, kernels: list[tuple[DenseKernel, float]]):
        lattices = [kernel.lattice for kernel, _ in kernels]
        rows = [0]
        for lat in lattices:
            rows.append(rows[-1] + lat.num_points + 1)
        entries = [0]
        for lat in lattices:
            entries.append(entries[-1] + lat.splat_points.numel())
        self.splat_index = torch.cat([lat.splat_points for lat in lattices])
        self.splat_bags = torch.cat([lat.splat_bags + e for lat, e in zip(lattices, entries)])
        self.splat_weights = torch.cat([kernel.splat_weights for kernel, _ in kernels])
        self.blur = []  # per axis: (index, weights) over the joint table in bags of 3
        for axis in range(max(lat.dim for lat in lattices) + 1):
            index, weights = [], []
            for lat, r in zip(lattices, rows):
                if axis <= lat.dim:
                    index.append(lat.blur_index[axis] + r)
                    weights.append(lat.blur_weights)
                else:  # this lattice has no such axis: keep its values
                    index.append(torch.arange(r, r + lat.num_points + 1, dtype=torch.int32,
                                              device=lat.blur_index.device).repeat_interleave(3))
                    weights.append(torch.tensor([1.0, 0.0, 0.0], device=lat.blur_weights.device)
                                   .repeat(lat.num_points + 1))
            self.blur.append((torch.cat(index), torch.cat(weights)))
        self.blur_bags = torch.arange(0, 3 * rows[-1] + 1, 3, dtype=torch.int32, device=self.splat_index.device)
        offsets = torch.cat([kernel.lattice.offsets + r for (kernel, _), r in zip(kernels, rows)], 1)
        self.index = offsets.reshape(-1)  # flat, with explicit bag starts: faster than a 2-D input
        self.bags = torch.arange(0, offsets.numel() + 1, offsets.shape[1], dtype=offsets.dtype, device=offsets.device)
        self.weights = torch.cat([kernel.slice_weights(weight) for kernel, weight in kernels], 1).reshape(-1)

    def __call__(self, q: Tensor) -> Tensor:
        table = F.embedding_bag(self.splat_index, q, self.splat_bags, mode="sum", per_sample_weights=self.splat_weights)
        for index, weights in self.blur:
            table = F.embedding_bag(index, table, self.blur_bags, mode="sum", per_sample_weights=weights,
                                    include_last_offset=True)
        return F.embedding_bag(self.index, table, self.bags, mode="sum", per_sample_weights=self.weights,
                               include_last_offset=True)


@dataclass(frozen=True)
class SubsetKernel:
    """The normalised kernel of a subset of the points (their lattice values splatted from the subset alone),
    with the lattice and normalisation of all points, to slice the subset's messages at every point."""

    kernel: DenseKernel  # over the subset
    lattice: Lattice  # over all points
    norm: Tensor  # (N,) 1 / sqrt(K 1) at every point, K 1 sliced from the subset's splat of ones



def subset_kernel(features: Tensor, points: Tensor, row: int = 0) -> SubsetKernel:
    """The kernel of points (n,) int64 of all points with features (N,d), in the lattice of all of them."""
    lattice = build_lattice(features, row)
    sub = restrict(lattice, points)
    ones = torch.bincount(sub.offsets.reshape(-1), sub.weights.reshape(-1), minlength=lattice.num_points + 1)
    norm = (slice_(lattice, blur(lattice, ones.to(torch.float32)[:, None]))[:, 0] + 1e-20).rsqrt()
    sub_norm = norm.index_select(0, points)
    return SubsetKernel(DenseKernel(sub, sub_norm, splat_weights(sub, sub_norm)), lattice, norm)


class FinalMessages:
    """The last mean-field step's messages at every pixel from a coarse q (n,C) on every f-th pixel of every f-th
    row: the bilateral kernel sliced at each pixel's own position and colour, plus the spatial message of the
    coarse pixel whose block holds it, in one gather over both tables."""

    def __init__(self, bilateral: SubsetKernel | None, bilateral_weight: float, size: tuple[int, int], step: int,
                 spatial: DenseKernel | None, spatial_weight: float):
        H, W = size
        self.bilateral, self.spatial, self.spatial_weight = bilateral, spatial, spatial_weight
        parts, weights = [], []
        rows = 0
        if bilateral is not None:
            lat = bilateral.lattice
            parts.append(lat.offsets)
            weights.append(lat.weights * (bilateral.norm * (lat.alpha * bilateral_weight))[:, None])
            rows = lat.num_points + 1
        if spatial is not None:
            ys = torch.arange(H, device=spatial.norm.device) // step
            xs = torch.arange(W, device=spatial.norm.device) // step
            block = (ys[:, None] * (-(-W // step)) + xs[None]).reshape(-1, 1) + rows
            parts.append(block.to(torch.int32))
            weights.append(torch.ones(H * W, 1, device=spatial.norm.device))
        index = torch.cat(parts, 1)
        self.index = index.reshape(-1)
        self.weights = torch.cat(weights, 1).reshape(-1)
        self.bags = torch.arange(0, index.numel() + 1, index.shape[1], dtype=index.dtype, device=index.device)

    def __call__(self, q: Tensor) -> Tensor:
        """q (n,C) on the coarse pixels -> messages (N,C) at every pixel."""
        tables = []
        if self.bilateral is not None:
            tables.append(self.bilateral.kernel.lattice_values(q))
        if self.spatial is not None:
            tables.append(self.spatial.apply(q, self.spatial_weight))
        table = tables[0] if len(tables) == 1 else torch.cat(tables)
        return F.embedding_bag(self.index, table, self.bags, mode="sum", per_sample_weights=self.weights,
                               include_last_offset=True)

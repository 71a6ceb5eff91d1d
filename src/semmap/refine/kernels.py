"""Dense-CRF pairwise kernels on the permutohedral lattice, normalised as pydensecrf's NORMALIZE_SYMMETRIC."""

from __future__ import annotations

from dataclasses import dataclass

import torch
import torch.nn.functional as F
from torch import Tensor

from semmap.refine.lattice import Lattice, blur, build_lattice, slice_, splat, splat_weights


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


def dense_kernel(features: Tensor) -> DenseKernel:
    """The normalised kernel over points with features (N,d), already divided by the kernel widths."""
    lattice = build_lattice(features)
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

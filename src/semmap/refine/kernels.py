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
    """sum_k w_k K~_k q for several kernels in one slicing pass (their lattices side by side)."""

    def __init__(self, kernels: list[tuple[DenseKernel, float]]):
        self.kernels = [k for k, _ in kernels]
        offsets, weights = [], []
        start = 0
        for kernel, weight in kernels:
            offsets.append(kernel.lattice.offsets + start)
            weights.append(kernel.slice_weights(weight))
            start += kernel.lattice.num_points + 1
        offsets = torch.cat(offsets, 1)
        self.index = offsets.reshape(-1)  # flat, with explicit bag starts: faster than a 2-D input
        self.bags = torch.arange(0, offsets.numel() + 1, offsets.shape[1], dtype=offsets.dtype, device=offsets.device)
        self.weights = torch.cat(weights, 1).reshape(-1)

    def __call__(self, q: Tensor) -> Tensor:
        table = torch.cat([kernel.lattice_values(q) for kernel in self.kernels], 0)
        return F.embedding_bag(self.index, table, self.bags, mode="sum", per_sample_weights=self.weights,
                               include_last_offset=True)

"""Voxel keys as OctoMap computes them, and packed 64-bit keys.

Keys follow OctoMap exactly (16-bit tree): key = floor(coord / resolution) + 32768 per axis, computed from the
float32 coordinate in double precision (OctoMap stores points as float32). A voxel's centre is
(key - 32768 + 0.5) * resolution.
"""

from __future__ import annotations

import torch
from torch import Tensor

TREE_DEPTH = 16
TREE_MAX_VAL = 1 << (TREE_DEPTH - 1)  # 32768
KEY_LIMIT = 1 << TREE_DEPTH  # keys are 0 .. 65535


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

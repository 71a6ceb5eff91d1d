"""Pinhole projection with OpenCV axes (x right, y down, z forward)."""

from __future__ import annotations

import torch
from torch import Tensor


def pixel_grid(height: int, width: int, dtype=torch.float32, device=None) -> tuple[Tensor, Tensor]:
    """(H,W) u (column) and v (row) coordinates of pixel centres."""
    v, u = torch.meshgrid(
        torch.arange(height, dtype=dtype, device=device),
        torch.arange(width, dtype=dtype, device=device),
        indexing="ij",
    )
    return u, v


def unproject_depth(depth: Tensor, K: Tensor) -> Tensor:
    """Depth (H,W) metres, K (3,3) -> points in the camera frame (H,W,3); z = depth."""
    u, v = pixel_grid(*depth.shape[-2:], dtype=depth.dtype, device=depth.device)
    K = K.to(depth.dtype)
    x = (u - K[0, 2]) / K[0, 0] * depth
    y = (v - K[1, 2]) / K[1, 1] * depth
    return torch.stack([x, y, depth], dim=-1)


def project_points(points_c: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """Points in the camera frame (N,3) -> pixel coordinates (N,2) as (u, v), and depth z (N,)."""
    K = K.to(points_c.dtype)
    z = points_c[:, 2]
    safe_z = torch.where(z.abs() > 1e-12, z, torch.ones_like(z))
    u = K[0, 0] * points_c[:, 0] / safe_z + K[0, 2]
    v = K[1, 1] * points_c[:, 1] / safe_z + K[1, 2]
    return torch.stack([u, v], dim=-1), z


def transform_points(T: Tensor, points: Tensor) -> Tensor:
    """Apply a 4x4 rigid transform T to points (N,3) -> (N,3)."""
    T = T.to(points.dtype)
    return points @ T[:3, :3].T + T[:3, 3]

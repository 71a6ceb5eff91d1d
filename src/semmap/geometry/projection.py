"""Pinhole projection with OpenCV axes (x right, y down, z forward): one copy of each formula.

pixel_rays is the one unprojection of pixel centres (x/z, y/z); ray_grid caches it (computed in float64,
stored as float32) for unproject_pixels. project_points is the one projection; project_world adds the
world-to-camera transform.
"""

from __future__ import annotations

from functools import lru_cache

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


def pixel_rays(K: Tensor, height: int, width: int, dtype=torch.float32, device=None) -> Tensor:
    """K (3,3) -> (H,W,2) (x/z, y/z) of the ray through each pixel centre, computed in dtype."""
    u, v = pixel_grid(height, width, dtype=dtype, device=device)
    K = K.to(device=u.device, dtype=dtype)
    return torch.stack([(u - K[0, 2]) / K[0, 0], (v - K[1, 2]) / K[1, 1]], dim=-1)


@lru_cache(maxsize=16)
def _ray_grid(fx: float, fy: float, cx: float, cy: float, height: int, width: int) -> Tensor:
    """(H*W,2) float32 (x/z, y/z) of each pixel centre (computed in float64)."""
    K = torch.tensor([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]], dtype=torch.float64)
    return pixel_rays(K, height, width, dtype=torch.float64).reshape(-1, 2).to(torch.float32)


def ray_grid(K: Tensor, height: int, width: int) -> Tensor:
    """K (3,3) -> cached (H*W,2) float32 (x/z, y/z) of each pixel centre, row-major; do not modify it."""
    K = K.to(torch.float64)
    return _ray_grid(float(K[0, 0]), float(K[1, 1]), float(K[0, 2]), float(K[1, 2]), int(height), int(width))


def unproject_uv(uv: Tensor, z: Tensor, K: Tensor) -> Tensor:
    """Pixels (N,2) (u, v) at camera depth z (N,) -> camera-frame points (N,3), in uv's dtype."""
    K = K.to(uv.dtype)
    x = (uv[:, 0] - K[0, 2]) / K[0, 0] * z
    y = (uv[:, 1] - K[1, 2]) / K[1, 1] * z
    return torch.stack([x, y, z.to(uv.dtype)], dim=-1)


def unproject_depth(depth: Tensor, K: Tensor) -> Tensor:
    """Depth (H,W) metres, K (3,3) -> points in the camera frame (H,W,3); z = depth."""
    xy = pixel_rays(K, *depth.shape[-2:], dtype=depth.dtype, device=depth.device) * depth[..., None]
    return torch.cat([xy, depth[..., None]], dim=-1)


def unproject_pixels(depth: Tensor, K: Tensor, T_wc: Tensor, valid: Tensor) -> tuple[Tensor, Tensor]:
    """World points (N,3) float32 of the valid pixels (row-major order) and their flat pixel indices (N,).

    depth (H,W) metres, K (3,3), T_wc (4,4) camera-to-world, valid (H,W) bool.
    """
    H, W = depth.shape[-2:]
    index = valid.reshape(-1).nonzero().squeeze(1)
    z = depth.reshape(-1).index_select(0, index).to(torch.float32)
    xy = ray_grid(K, H, W).index_select(0, index)
    points_c = torch.cat([xy * z[:, None], z[:, None]], dim=1)
    T = T_wc.to(torch.float32)
    return torch.addmm(T[:3, 3], points_c, T[:3, :3].T), index


def project_points(points_c: Tensor, K: Tensor) -> tuple[Tensor, Tensor]:
    """Points in the camera frame (N,3) -> pixel coordinates (N,2) as (u, v), and depth z (N,)."""
    K = K.to(points_c.dtype)
    z = points_c[:, 2]
    safe_z = torch.where(z.abs() > 1e-12, z, torch.ones_like(z))
    u = K[0, 0] * points_c[:, 0] / safe_z + K[0, 2]
    v = K[1, 1] * points_c[:, 1] / safe_z + K[1, 2]
    return torch.stack([u, v], dim=-1), z


def world_to_camera(points_w: Tensor, T_wc: Tensor) -> Tensor:
    """World points (N,3) -> camera-frame points (N,3) float32; T_wc (4,4) camera-to-world, inverted in float64."""
    T_cw = torch.linalg.inv(T_wc.to(torch.float64))
    R, t = T_cw[:3, :3].to(torch.float32), T_cw[:3, 3].to(torch.float32)
    return torch.addmm(t, points_w.to(torch.float32), R.T)


def project_world(points_w: Tensor, K: Tensor, T_wc: Tensor) -> tuple[Tensor, Tensor]:
    """World points (N,3) -> pixel coordinates (N,2) (u, v) and camera depth z (N,), float32.

    The inverse of unproject_pixels: z <= 0 (behind the camera) gives meaningless (u, v); mask it.
    """
    return project_points(world_to_camera(points_w, T_wc), K)


def transform_points(T: Tensor, points: Tensor) -> Tensor:
    """Apply a 4x4 rigid transform T to points (N,3) -> (N,3)."""
    T = T.to(points.dtype)
    return points @ T[:3, :3].T + T[:3, 3]

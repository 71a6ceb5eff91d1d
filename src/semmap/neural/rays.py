"""Camera rays for pixels and the samples along them (pure functions)."""

from __future__ import annotations

import torch
from torch import Tensor


def pixel_rays_world(K: Tensor, T_wc: Tensor, uv: Tensor) -> tuple[Tensor, Tensor]:
    """Pixel coordinates uv (R,2) (pixel centres at integers) of a camera K (3,3) at T_wc (4,4) -> origins (R,3)
    and directions (R,3) in the world, scaled so that the ray parameter t is the camera z-depth."""
    K, T_wc = K.to(uv), T_wc.to(uv)
    x = (uv[:, 0] - K[0, 2]) / K[0, 0]
    y = (uv[:, 1] - K[1, 2]) / K[1, 1]
    dirs_c = torch.stack([x, y, torch.ones_like(x)], dim=1)
    dirs_w = dirs_c @ T_wc[:3, :3].T
    return T_wc[:3, 3].expand_as(dirs_w), dirs_w


def resized_intrinsics(K: Tensor, height: int, width: int, h: int, w: int) -> Tensor:
    """K (3,3) of a height x width image -> the same camera's K for the image resized to h x w (pixel centres
    at integers: c' = (c + 0.5) s - 0.5)."""
    K = K.clone().to(torch.float32)
    sx, sy = w / width, h / height
    K[0, 0], K[1, 1] = K[0, 0] * sx, K[1, 1] * sy
    K[0, 2], K[1, 2] = (K[0, 2] + 0.5) * sx - 0.5, (K[1, 2] + 0.5) * sy - 0.5
    return K


def box_range(origins: Tensor, dirs: Tensor, lo: Tensor, hi: Tensor, near: float) -> tuple[Tensor, Tensor]:
    """Where rays (R,3), (R,3) run inside the box [lo, hi]: near (R,) (at least `near`) and far (R,) ray
    parameters; far <= near where a ray misses the box."""
    safe = torch.where(dirs.abs() < 1e-9, torch.full_like(dirs, 1e-9), dirs)
    t0, t1 = (lo.to(dirs) - origins) / safe, (hi.to(dirs) - origins) / safe
    enter = torch.minimum(t0, t1).max(dim=1).values.clamp_min(near)
    leave = torch.maximum(t0, t1).min(dim=1).values
    return enter, leave


def stratified_depths(near, far, rays: int, samples: int, generator: torch.Generator | None = None,
                      jitter: bool = True, device=None) -> Tensor:
    """(R,S) sorted depths: one sample in each of S equal bins of [near, far] (bin centres when not jittered);
    near and far are numbers or (R,) tensors."""
    near = torch.as_tensor(near, dtype=torch.float32, device=device).expand(rays)[:, None]
    far = torch.as_tensor(far, dtype=torch.float32, device=device).expand(rays)[:, None]
    u = torch.rand(rays, samples, generator=generator, device=device) if jitter else \
        torch.full((rays, samples), 0.5, device=device)
    return near + (torch.arange(samples, device=device) + u) / samples * (far - near)


def surface_depths(depth: Tensor, samples: int, band: float, generator: torch.Generator | None = None,
                   jitter: bool = True) -> Tensor:
    """(R,S) sorted depths spread over [depth - band, depth + band] around each ray's depth (R,)."""
    offsets = stratified_depths(-band, band, depth.shape[0], samples, generator, jitter, depth.device)
    return depth[:, None] + offsets


def ray_samples(near, far, depth: Tensor, strat: int, surface: int, band: float,
                generator: torch.Generator | None = None, jitter: bool = True) -> Tensor:
    """(R, strat + surface) sorted sample depths: stratified over [near, far] (numbers or (R,)) and, where depth
    (R,) is valid (> 0), near-surface samples around it; rays without depth get theirs stratified too."""
    R = depth.shape[0]
    t = stratified_depths(near, far, R, strat, generator, jitter, depth.device)
    if surface > 0:
        valid = depth > 0
        around = surface_depths(torch.where(valid, depth, torch.zeros_like(depth)), surface, band, generator, jitter)
        spread = stratified_depths(near, far, R, surface, generator, jitter, depth.device)
        t = torch.cat([t, torch.where(valid[:, None], around, spread).clamp_min(1e-3)], dim=1)
    return t.sort(dim=1).values

"""Volume rendering as the paper writes it (section 3.2): weights from per-sample densities, then compositing."""

from __future__ import annotations

import torch
from torch import Tensor


def render_weights(sigma: Tensor) -> Tensor:
    """w_n = exp(-sum_{i<n} sigma_i) (1 - exp(-sigma_n)) along each ray: sigma (R,S) >= 0, samples near to far
    -> (R,S), non-negative, summing to at most one per ray (one minus the light that passes every sample)."""
    passed = torch.cumsum(sigma, dim=1) - sigma  # exclusive sum
    return torch.exp(-passed) * (1.0 - torch.exp(-sigma))


def composite(weights: Tensor, values: Tensor) -> Tensor:
    """sum_n w_n v_n: weights (R,S), values (R,S,D) -> (R,D) (or (R,S) -> (R,))."""
    if values.dim() == 2:
        return (weights * values).sum(dim=1)
    return torch.bmm(weights[:, None, :], values)[:, 0]  # one small product per ray: faster than multiply-and-sum


def first_crossing(t: Tensor, sdf: Tensor) -> tuple[Tensor, Tensor]:
    """The first + to - sign change of sdf (R,S) along sorted depths t (R,S), linearly interpolated -> depth (R,)
    and found (R,) bool (False: the ray crosses no surface)."""
    change = (sdf[:, :-1] > 0) & (sdf[:, 1:] <= 0)
    found = change.any(dim=1)
    k = torch.where(found, change.float().argmax(dim=1), torch.zeros_like(found, dtype=torch.int64))
    t0, t1 = t.gather(1, k[:, None])[:, 0], t.gather(1, k[:, None] + 1)[:, 0]
    s0, s1 = sdf.gather(1, k[:, None])[:, 0], sdf.gather(1, k[:, None] + 1)[:, 0]
    depth = t0 + (t1 - t0) * s0 / (s0 - s1).clamp_min(1e-9)
    return torch.where(found, depth, torch.zeros_like(depth)), found

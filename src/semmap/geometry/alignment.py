"""Umeyama least-squares alignment of point sets: SE(3) (rotation, translation) or Sim(3) (with scale)."""

from __future__ import annotations

import torch
from torch import Tensor


class DegenerateAlignment(ValueError):
    """The points do not determine an alignment (fewer than 3, or all on a line)."""


def umeyama(source: Tensor, target: Tensor, with_scale: bool = False) -> tuple[Tensor, Tensor, float]:
    """R (3,3), t (3,), s minimising sum |target_i - (s R source_i + t)|^2 over points (N,3) (Umeyama 1991).

    Without scale s = 1. float64 throughout.
    """
    x = torch.as_tensor(source, dtype=torch.float64)
    y = torch.as_tensor(target, dtype=torch.float64)
    if x.shape != y.shape or x.ndim != 2 or x.shape[1] != 3:
        raise ValueError(f"need two (N,3) point sets of the same shape, got {tuple(x.shape)} and {tuple(y.shape)}")
    if x.shape[0] < 3:
        raise DegenerateAlignment(f"{x.shape[0]} point pair(s): alignment needs at least 3")
    mean_x, mean_y = x.mean(0), y.mean(0)
    xc, yc = x - mean_x, y - mean_y
    var_x = (xc * xc).sum() / x.shape[0]
    cov = yc.T @ xc / x.shape[0]
    U, d, Vh = torch.linalg.svd(cov)
    if int((d > torch.finfo(d.dtype).eps).sum()) < 2:
        raise DegenerateAlignment("points are (nearly) collinear: the rotation is not determined")
    S = torch.eye(3, dtype=torch.float64)
    if torch.linalg.det(U) * torch.linalg.det(Vh) < 0:
        S[2, 2] = -1.0
    R = U @ S @ Vh
    s = float((d * S.diagonal()).sum() / var_x) if with_scale else 1.0
    t = mean_y - s * (R @ mean_x)
    return R, t, s


def similarity_matrix(R: Tensor, t: Tensor, s: float = 1.0) -> Tensor:
    """(4,4) [[s R, t], [0, 1]]."""
    S = torch.eye(4, dtype=torch.float64)
    S[:3, :3] = s * R.to(torch.float64)
    S[:3, 3] = t.to(torch.float64)
    return S


def apply_similarity(T_wc: Tensor, R: Tensor, t: Tensor, s: float = 1.0) -> Tensor:
    """Poses (N,4,4) moved by x -> s R x + t: positions are mapped, rotations turned by R, still rigid."""
    out = T_wc.to(torch.float64).clone()
    out[:, :3, :3] = R.to(torch.float64) @ out[:, :3, :3]
    out[:, :3, 3] = s * out[:, :3, 3] @ R.to(torch.float64).T + t.to(torch.float64)
    return out

"""Rigid transforms as 4x4 matrices, and unit quaternions (x, y, z, w) as in the TUM format."""

from __future__ import annotations

import torch
from torch import Tensor


def invert(T: Tensor) -> Tensor:
    """Inverse of rigid transforms (...,4,4)."""
    R, t = T[..., :3, :3], T[..., :3, 3:]
    out = torch.zeros_like(T)
    out[..., :3, :3] = R.transpose(-1, -2)
    out[..., :3, 3:] = -R.transpose(-1, -2) @ t
    out[..., 3, 3] = 1.0
    return out


def rigidity_error(T: Tensor) -> tuple[Tensor, Tensor]:
    """For (...,4,4): max |R^T R - I| and |det R - 1|; both ~0 for a proper rigid transform."""
    R = T[..., :3, :3].to(torch.float64)
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    ortho = (R.transpose(-1, -2) @ R - eye).abs().amax(dim=(-1, -2))
    det = (torch.linalg.det(R) - 1.0).abs()
    return ortho, det


def is_rigid(T: Tensor, tol: float = 1e-4) -> bool:
    """True when every transform in (...,4,4) has an orthonormal rotation with det 1 and last row 0 0 0 1."""
    ortho, det = rigidity_error(T)
    bottom = T[..., 3, :].to(torch.float64) - torch.tensor([0, 0, 0, 1.0], dtype=torch.float64, device=T.device)
    return bool((ortho <= tol).all() and (det <= tol).all() and (bottom.abs() <= tol).all())


def rotation_angle(R: Tensor) -> Tensor:
    """Angles (radians) of rotations (...,3,3), stable near 0 and pi."""
    skew = torch.stack([R[..., 2, 1] - R[..., 1, 2], R[..., 0, 2] - R[..., 2, 0], R[..., 1, 0] - R[..., 0, 1]], -1)
    trace = R[..., 0, 0] + R[..., 1, 1] + R[..., 2, 2]
    return torch.atan2(skew.norm(dim=-1) / 2, (trace - 1) / 2)


def quat_to_matrix(q: Tensor) -> Tensor:
    """Unit quaternions (...,4) as (x, y, z, w) -> rotation matrices (...,3,3)."""
    q = q / q.norm(dim=-1, keepdim=True)
    x, y, z, w = q.unbind(-1)
    return torch.stack(
        [
            1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w),
            2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w),
            2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y),
        ],
        dim=-1,
    ).reshape(q.shape[:-1] + (3, 3))


def matrix_to_quat(R: Tensor) -> Tensor:
    """Rotation matrices (...,3,3) -> unit quaternions (...,4) as (x, y, z, w) with w >= 0."""
    m = R.reshape(-1, 3, 3).to(torch.float64)
    trace = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    candidates = torch.stack(
        [
            torch.stack([m[:, 2, 1] - m[:, 1, 2], m[:, 0, 2] - m[:, 2, 0], m[:, 1, 0] - m[:, 0, 1], 1 + trace], -1),
            torch.stack([1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2], m[:, 0, 1] + m[:, 1, 0], m[:, 0, 2] + m[:, 2, 0],
                         m[:, 2, 1] - m[:, 1, 2]], -1),
            torch.stack([m[:, 0, 1] + m[:, 1, 0], 1 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], m[:, 1, 2] + m[:, 2, 1],
                         m[:, 0, 2] - m[:, 2, 0]], -1),
            torch.stack([m[:, 0, 2] + m[:, 2, 0], m[:, 1, 2] + m[:, 2, 1], 1 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1],
                         m[:, 1, 0] - m[:, 0, 1]], -1),
        ],
        dim=1,
    )  # (N,4 candidates,4): each is 4*q*q_k for the k-th largest component, numerically best when large
    diag = torch.stack([1 + trace, 1 + m[:, 0, 0] - m[:, 1, 1] - m[:, 2, 2],
                        1 + m[:, 1, 1] - m[:, 0, 0] - m[:, 2, 2], 1 + m[:, 2, 2] - m[:, 0, 0] - m[:, 1, 1]], -1)
    best = diag.argmax(dim=-1)
    q = candidates[torch.arange(m.shape[0]), best]
    q = q / q.norm(dim=-1, keepdim=True)
    q = torch.where(q[:, 3:4] < 0, -q, q)
    return q.reshape(R.shape[:-2] + (4,)).to(R.dtype)


def make_transform(R: Tensor, t: Tensor) -> Tensor:
    """Rotation (...,3,3) and translation (...,3) -> (...,4,4)."""
    T = torch.zeros(R.shape[:-2] + (4, 4), dtype=R.dtype, device=R.device)
    T[..., :3, :3] = R
    T[..., :3, 3] = t
    T[..., 3, 3] = 1.0
    return T


def look_at(eye: Tensor, target: Tensor, up: Tensor) -> Tensor:
    """Camera-to-world pose (4,4) of a camera at eye looking at target (OpenCV axes: y down)."""
    eye, target, up = (torch.as_tensor(a, dtype=torch.float64) for a in (eye, target, up))
    z = target - eye
    z = z / z.norm()
    x = torch.linalg.cross(z, up)
    x = x / x.norm()
    y = torch.linalg.cross(z, x)
    return make_transform(torch.stack([x, y, z], dim=1), eye)

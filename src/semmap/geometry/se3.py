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


# Poses from files are accepted as rigid within this: 7-Scenes stores rotations orthonormal to ~2e-4 (7-8 digits);
# a scaled (x2) or sheared rotation block is off by far more.
RIGID_TOLERANCE = 1e-3


def rigidity_error(T: Tensor) -> tuple[Tensor, Tensor]:
    """For (...,4,4): max |R^T R - I| and |det R - 1|; both ~0 for a proper rigid transform."""
    R = T[..., :3, :3].to(torch.float64)
    eye = torch.eye(3, dtype=R.dtype, device=R.device)
    ortho = (R.transpose(-1, -2) @ R - eye).abs().amax(dim=(-1, -2))
    det = (torch.linalg.det(R) - 1.0).abs()
    return ortho, det


def rigid_mask(T: Tensor, tol: float = RIGID_TOLERANCE) -> Tensor:
    """(...,4,4) -> (...) bool: finite, rotation orthonormal with det 1 and last row 0 0 0 1, each within tol.

    The one rule for every pose that enters the project (dataset pose files, trajectory files)."""
    T = torch.as_tensor(T).to(torch.float64)
    finite = torch.isfinite(T).all(dim=-1).all(dim=-1)
    eye = torch.eye(4, dtype=T.dtype, device=T.device)
    safe = torch.where(finite[..., None, None], T, eye)  # keep det and products clear of inf/NaN
    ortho, det = rigidity_error(safe)
    bottom = (safe[..., 3, :] - eye[3]).abs().amax(dim=-1)
    return finite & (ortho <= tol) & (det <= tol) & (bottom <= tol)


def is_rigid(T: Tensor, tol: float = RIGID_TOLERANCE) -> bool:
    """True when every transform in (...,4,4) passes `rigid_mask`."""
    return bool(rigid_mask(T, tol).all())


def rigid_problem(T: Tensor, tol: float = RIGID_TOLERANCE) -> str | None:
    """Why one transform (4,4) is not rigid under `rigid_mask`, in words with the numbers; None when it is."""
    T = torch.as_tensor(T).to(torch.float64)
    if not bool(torch.isfinite(T).all()):
        return "not a rigid transform: holds values that are not finite (NaN or inf)"
    ortho, det = (float(v) for v in rigidity_error(T))
    bottom = float((T[3] - torch.tensor([0, 0, 0, 1.0], dtype=T.dtype)).abs().max())
    if ortho > tol or det > tol:
        return (f"not a rigid transform: the rotation is not orthonormal with det 1 (max |R^T R - I| = {ortho:.3g}, "
                f"|det R - 1| = {det:.3g}, tolerance {tol:g}: a scale, a shear or a reflection)")
    if bottom > tol:
        return f"not a rigid transform: the last row is {_row(T[3])}, not 0 0 0 1"
    return None


def _row(values: Tensor) -> str:
    return " ".join(f"{float(v):g}" for v in values)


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

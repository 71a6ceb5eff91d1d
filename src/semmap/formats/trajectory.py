"""Trajectory files: TUM ('t tx ty tz qx qy qz qw'), one 4x4 per line (Replica), KITTI 3x4, Redwood .log."""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from semmap.errors import DataError
from semmap.geometry.se3 import make_transform, matrix_to_quat, quat_to_matrix
from semmap.types import Trajectory
from semmap.utils.io import require_file, write_text_atomic

log = logging.getLogger(__name__)
QUAT_NORM_TOLERANCE = 1e-2  # beyond this a quaternion is refused rather than renormalised


def _numeric_lines(path: Path, width: int, what: str, finite: bool = True) -> tuple[np.ndarray, list[int]]:
    """Rows of exactly `width` numbers (comments and blank lines skipped) and their line numbers."""
    require_file(path, what)
    rows, numbers = [], []
    for line_no, line in enumerate(path.read_text().splitlines(), start=1):
        text = line.strip()
        if not text or text.startswith("#"):
            continue
        parts = text.replace(",", " ").split()
        if len(parts) != width:
            raise DataError(path, f"line {line_no}: expected {width} numbers, found {len(parts)}")
        try:
            values = [float(p) for p in parts]
        except ValueError:
            raise DataError(path, f"line {line_no}: holds text that is not a number") from None
        if finite and not np.all(np.isfinite(values)):
            raise DataError(path, f"line {line_no}: holds a value that is not finite (NaN or inf)")
        rows.append(values)
        numbers.append(line_no)
    if not rows:
        raise DataError(path, f"{what} holds no poses")
    return np.array(rows, dtype=np.float64), numbers


def _check_increasing(path: Path, stamps: np.ndarray, line_numbers: list[int]) -> None:
    bad = np.nonzero(np.diff(stamps) <= 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(path, f"line {line_numbers[k]}: timestamp {stamps[k]:.6f} does not increase "
                              f"(previous {stamps[k - 1]:.6f})")


def read_tum(path: str | Path) -> Trajectory:
    """TUM format, camera-to-world, as ORB-SLAM2 writes CameraTrajectory.txt / KeyFrameTrajectory.txt."""
    path = Path(path)
    rows, line_numbers = _numeric_lines(path, 8, "TUM trajectory")
    _check_increasing(path, rows[:, 0], line_numbers)
    q = rows[:, 4:8]
    norms = np.linalg.norm(q, axis=1)
    far = np.nonzero(np.abs(norms - 1.0) > QUAT_NORM_TOLERANCE)[0]
    if far.size:
        k = int(far[0])
        raise DataError(path, f"line {line_numbers[k]}: quaternion has norm {norms[k]:.4f}, not a rotation")
    if np.any(np.abs(norms - 1.0) > 1e-6):
        log.warning("%s: %d quaternion(s) were not of unit norm and were normalised", path,
                    int(np.sum(np.abs(norms - 1.0) > 1e-6)))
    R = quat_to_matrix(torch.from_numpy(q))
    return Trajectory(torch.from_numpy(rows[:, 0]), make_transform(R, torch.from_numpy(rows[:, 1:4])))


def write_tum(path: str | Path, trajectory: Trajectory) -> Path:
    q = matrix_to_quat(trajectory.T_wc[:, :3, :3]).numpy()
    t = trajectory.positions.numpy()
    lines = [f"{s:.6f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {r[0]:.9f} {r[1]:.9f} {r[2]:.9f} {r[3]:.9f}"
             for s, p, r in zip(trajectory.timestamps.numpy(), t, q)]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_matrix_rows(path: str | Path, fps: float = 30.0, finite: bool = True) -> Trajectory:
    """One row-major 4x4 matrix per line (Replica traj.txt); timestamps are index / fps.

    With finite=False, lost poses (inf/NaN) pass through for the caller to skip.
    """
    rows, _ = _numeric_lines(Path(path), 16, "4x4 trajectory", finite)
    T = torch.from_numpy(rows.reshape(-1, 4, 4))
    return Trajectory(torch.arange(len(T), dtype=torch.float64) / fps, T)


def write_matrix_rows(path: str | Path, trajectory: Trajectory) -> Path:
    lines = [" ".join(f"{v:.12e}" for v in T.reshape(-1)) for T in trajectory.T_wc.numpy()]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_kitti(path: str | Path, fps: float = 10.0) -> Trajectory:
    """KITTI odometry poses: the top 3x4 of each matrix, row-major, one per line; timestamps index / fps."""
    rows, _ = _numeric_lines(Path(path), 12, "KITTI trajectory")
    T = torch.zeros(len(rows), 4, 4, dtype=torch.float64)
    T[:, :3, :] = torch.from_numpy(rows.reshape(-1, 3, 4))
    T[:, 3, 3] = 1.0
    return Trajectory(torch.arange(len(T), dtype=torch.float64) / fps, T)


def write_kitti(path: str | Path, trajectory: Trajectory) -> Path:
    lines = [" ".join(f"{v:.12e}" for v in T[:3].reshape(-1)) for T in trajectory.T_wc.numpy()]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_redwood_log(path: str | Path, fps: float = 30.0) -> tuple[list[int], Trajectory]:
    """Redwood .log: per pose a line 'id id next' and four matrix rows -> (frame ids, trajectory)."""
    path = require_file(Path(path), "Redwood trajectory log")
    lines = [(n, line.split()) for n, line in enumerate(path.read_text().splitlines(), start=1) if line.strip()]
    if not lines or len(lines) % 5:
        raise DataError(path, f"expected blocks of 5 lines (header + 4x4), found {len(lines)} non-empty lines")
    ids, poses = [], []
    for k in range(0, len(lines), 5):
        line_no, header = lines[k]
        try:
            ids.append(int(header[0]))
            block = np.array([[float(v) for v in lines[k + r][1]] for r in range(1, 5)])
        except (ValueError, IndexError):
            raise DataError(path, f"line {line_no}: malformed pose block") from None
        if block.shape != (4, 4):
            raise DataError(path, f"line {line_no}: pose block is not 4x4")
        poses.append(block)
    T = torch.from_numpy(np.stack(poses))
    return ids, Trajectory(torch.tensor(ids, dtype=torch.float64) / fps, T)

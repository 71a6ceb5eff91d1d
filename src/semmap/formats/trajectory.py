"""Trajectory files: TUM ('t tx ty tz qx qy qz qw'), one 4x4 per line (Replica), KITTI 3x4, Redwood .log.

Every reader returns a `Trajectory` of camera-to-world poses and refuses bad files with a `DataError` that names
the file and the line: a malformed line, a value that is not finite, timestamps that do not increase, a
quaternion far from unit norm (one close to it is renormalised with a warning), a matrix that is not a rigid
transform. `read_trajectory` picks the reader from `format` or detects it from the file; `nearest_indices` is
the nearest-timestamp association that evo uses.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch

from semmap.errors import DataError
from semmap.geometry.se3 import make_transform, matrix_to_quat, quat_to_matrix, rigid_mask, rigid_problem
from semmap.types import Trajectory
from semmap.utils.io import read_text, require_file, write_text_atomic

log = logging.getLogger(__name__)
QUAT_NORM_TOLERANCE = 1e-2  # beyond this a quaternion is refused rather than renormalised
QUAT_WARN_TOLERANCE = 1e-3  # beyond this a renormalised quaternion is warned about (4-decimal files stay below)
FORMATS = ("tum", "rows4x4", "kitti", "redwood")
STAMPED_FORMATS = ("tum",)  # the others carry no timestamps: frames are associated by index
FIELDS = {8: "tum", 16: "rows4x4", 12: "kitti", 3: "redwood"}


def _numeric_lines(path: Path, width: int, what: str, finite: bool = True) -> tuple[np.ndarray, list[int]]:
    """Rows of exactly `width` numbers (comments and blank lines skipped) and their line numbers."""
    rows, numbers = [], []
    text_lines = read_text(path, what).splitlines()
    for line_no, line in enumerate(text_lines, start=1):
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
    """Refuse timestamps that go back; equal neighbours only warn (TUM's fr2/desk ground truth has one)."""
    step = np.diff(stamps)
    bad = np.nonzero(step < 0)[0]
    if bad.size:
        k = int(bad[0]) + 1
        raise DataError(path, f"line {line_numbers[k]}: timestamp {stamps[k]:.6f} is earlier than the previous "
                              f"one ({stamps[k - 1]:.6f}): timestamps must increase")
    same = np.nonzero(step == 0)[0]
    if same.size:
        log.warning("%s: %d timestamp(s) repeat the previous one (first at line %d); both poses are kept",
                    path, same.size, line_numbers[int(same[0]) + 1])


def lost_pose_mask(T: np.ndarray) -> np.ndarray:
    """(...,4,4) -> (...) bool: poses marked lost, i.e. with no finite value in the top 3x4 (ScanNet writes -inf)."""
    T = np.asarray(T, dtype=np.float64)
    return ~np.isfinite(T[..., :3, :]).any(axis=(-1, -2))


def _check_rigid(path: Path, T: np.ndarray, line_numbers: list[int], lost_allowed: bool = False) -> None:
    """Refuse matrices (N,4,4) that are not rigid transforms (`se3.rigid_mask`, the one rule for poses).

    With lost_allowed, poses marked lost (`lost_pose_mask`) are let through for the caller to skip."""
    ok = rigid_mask(torch.from_numpy(T)).numpy()
    if lost_allowed:
        ok |= lost_pose_mask(T)
    bad = np.nonzero(~ok)[0]
    if bad.size:
        k = int(bad[0])
        raise DataError(path, f"line {line_numbers[k]}: {rigid_problem(torch.from_numpy(T[k]))}")


def _check_writable(trajectory: Trajectory) -> None:
    if not torch.isfinite(trajectory.T_wc).all() or not torch.isfinite(trajectory.timestamps).all():
        raise ValueError("trajectory holds values that are not finite; leave lost poses out before writing")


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
    off = np.abs(norms - 1.0) > QUAT_WARN_TOLERANCE
    if off.any():
        log.warning("%s: %d quaternion(s) were not of unit norm (first at line %d, norm %.4f) and were normalised",
                    path, int(off.sum()), line_numbers[int(np.argmax(off))], norms[int(np.argmax(off))])
    R = quat_to_matrix(torch.from_numpy(q))
    return Trajectory(torch.from_numpy(rows[:, 0]), make_transform(R, torch.from_numpy(rows[:, 1:4])))


def write_tum(path: str | Path, trajectory: Trajectory) -> Path:
    """'t tx ty tz qx qy qz qw' per pose; written atomically."""
    _check_writable(trajectory)
    q = matrix_to_quat(trajectory.T_wc[:, :3, :3]).numpy()
    t = trajectory.positions.numpy()
    lines = [f"{s:.6f} {p[0]:.9f} {p[1]:.9f} {p[2]:.9f} {r[0]:.9f} {r[1]:.9f} {r[2]:.9f} {r[3]:.9f}"
             for s, p, r in zip(trajectory.timestamps.numpy(), t, q)]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_matrix_rows(path: str | Path, fps: float = 30.0, finite: bool = True) -> Trajectory:
    """One row-major 4x4 matrix per line (Replica traj.txt); timestamps are index / fps.

    With finite=False, lost poses (no finite value in the top 3x4: `lost_pose_mask`) pass through for the caller
    to skip; a pose only partly not finite is refused.
    """
    path = Path(path)
    rows, line_numbers = _numeric_lines(path, 16, "4x4 trajectory", finite)
    T = rows.reshape(-1, 4, 4)
    _check_rigid(path, T, line_numbers, lost_allowed=not finite)
    return Trajectory(torch.arange(len(T), dtype=torch.float64) / fps, torch.from_numpy(T))


def write_matrix_rows(path: str | Path, trajectory: Trajectory) -> Path:
    _check_writable(trajectory)
    lines = [" ".join(f"{v:.17e}" for v in T.reshape(-1)) for T in trajectory.T_wc.numpy()]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_kitti(path: str | Path, fps: float = 10.0) -> Trajectory:
    """KITTI odometry poses: the top 3x4 of each matrix, row-major, one per line; timestamps index / fps."""
    path = Path(path)
    rows, line_numbers = _numeric_lines(path, 12, "KITTI trajectory")
    T = np.zeros((len(rows), 4, 4), dtype=np.float64)
    T[:, :3, :] = rows.reshape(-1, 3, 4)
    T[:, 3, 3] = 1.0
    _check_rigid(path, T, line_numbers)
    return Trajectory(torch.arange(len(T), dtype=torch.float64) / fps, torch.from_numpy(T))


def write_kitti(path: str | Path, trajectory: Trajectory) -> Path:
    _check_writable(trajectory)
    lines = [" ".join(f"{v:.17e}" for v in T[:3].reshape(-1)) for T in trajectory.T_wc.numpy()]
    return write_text_atomic(path, "\n".join(lines) + "\n")


def read_redwood_log(path: str | Path, fps: float = 30.0) -> tuple[list[int], Trajectory]:
    """Redwood .log: per pose a line 'id id next' and four matrix rows -> (frame ids, trajectory)."""
    path = Path(path)
    lines = [(n, line.split()) for n, line in enumerate(read_text(path, "Redwood trajectory log").splitlines(), start=1)
             if line.strip()]
    if not lines or len(lines) % 5:
        raise DataError(path, f"expected blocks of 5 lines (header + 4x4), found {len(lines)} non-empty lines")
    ids, poses, numbers = [], [], []
    for k in range(0, len(lines), 5):
        line_no, header = lines[k]
        try:
            ids.append(int(header[0]))
            block = np.array([[float(v) for v in lines[k + r][1]] for r in range(1, 5)])
        except (ValueError, IndexError):
            raise DataError(path, f"line {line_no}: malformed pose block") from None
        if block.shape != (4, 4):
            raise DataError(path, f"line {line_no}: pose block is not 4x4")
        if not np.isfinite(block).all():
            raise DataError(path, f"line {line_no}: pose block holds a value that is not finite (NaN or inf)")
        poses.append(block)
        numbers.append(line_no)
    T = np.stack(poses)
    _check_rigid(path, T, numbers)
    return ids, Trajectory(torch.tensor(ids, dtype=torch.float64) / fps, torch.from_numpy(T))


def write_redwood_log(path: str | Path, ids: list[int], trajectory: Trajectory) -> Path:
    """Redwood .log: 'id id next' then the 4x4 rows, per pose."""
    _check_writable(trajectory)
    if len(ids) != len(trajectory):
        raise ValueError(f"{len(ids)} frame ids for {len(trajectory)} poses")
    blocks = []
    for i, T in zip(ids, trajectory.T_wc.numpy()):
        blocks.append(f"{i} {i} {i + 1}\n" + "\n".join(" ".join(f"{v:.17e}" for v in row) for row in T))
    return write_text_atomic(path, "\n".join(blocks) + "\n")


def detect_format(path: str | Path) -> str:
    """'tum', 'rows4x4', 'kitti' or 'redwood' from the number of fields on the first data line."""
    path = require_file(Path(path), "trajectory file")
    if path.suffix == ".log":
        return "redwood"
    for line_no, line in enumerate(read_text(path, "trajectory file").splitlines(), start=1):
        text = line.strip()
        if text and not text.startswith("#"):
            width = len(text.replace(",", " ").split())
            if width not in FIELDS:
                raise DataError(path, f"line {line_no}: {width} fields fit no trajectory format (TUM 8, "
                                      f"4x4 rows 16, KITTI 12, Redwood .log 3+4x4); set the format explicitly")
            return FIELDS[width]
    raise DataError(path, "trajectory file holds no poses")


def read_trajectory(path: str | Path, format: str | None = None, fps: float = 30.0) -> Trajectory:
    """Any supported trajectory file; format None = detected. Index formats get timestamps index / fps."""
    format = format or detect_format(path)
    if format == "tum":
        return read_tum(path)
    if format == "rows4x4":
        return read_matrix_rows(path, fps=fps)
    if format == "kitti":
        return read_kitti(path, fps=fps)
    if format == "redwood":
        return read_redwood_log(path, fps=fps)[1]
    raise DataError(path, f"unknown trajectory format {format!r}; one of {', '.join(FORMATS)}")


def nearest_indices(query: np.ndarray, stamps: np.ndarray, max_dt: float) -> np.ndarray:
    """For each query time (M,), the index of the nearest of the increasing `stamps` (N,), -1 beyond max_dt.

    Ties go to the earlier stamp, as in evo's `matching_time_indices`.
    """
    query = np.asarray(query, dtype=np.float64).reshape(-1)
    stamps = np.asarray(stamps, dtype=np.float64).reshape(-1)
    out = np.full(query.shape, -1, dtype=np.int64)
    if stamps.size == 0 or query.size == 0:
        return out
    upper = np.minimum(np.searchsorted(stamps, query, side="right"), stamps.size - 1)
    lower = np.maximum(upper - 1, 0)
    d_upper = np.abs(stamps[upper] - query)
    d_lower = np.where(upper > 0, np.abs(query - stamps[lower]), np.inf)
    best = np.where(d_upper < d_lower, upper, lower)
    d_best = np.minimum(d_upper, d_lower)
    inside = (query >= stamps[0] - max_dt) & (query <= stamps[-1] + max_dt) & (d_best <= max_dt)
    out[inside] = best[inside]
    return out

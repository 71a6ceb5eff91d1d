"""Trajectory metrics as evo computes them: association, Umeyama alignment, ATE and RPE.

`evaluate_trajectory(est, ref)` gives the report block (ate_rmse, ate_mean, ate_median, ate_std, ate_min,
ate_max, rpe_trans_rmse, rpe_rot_rmse_deg, matched, unmatched, ...). It follows `evo_ape tum ref est -a` and
`evo_rpe tum ref est -a`: the shorter trajectory's poses are matched to the nearest stamp of the longer within
max_dt (0.01 s, evo's default), positions are aligned with Umeyama (SE(3), Sim(3) or none), the ATE is the
translation error per matched pose, the RPE compares consecutive matched poses (delta in frames).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from semmap.errors import SemmapError
from semmap.formats.trajectory import nearest_indices
from semmap.geometry.alignment import DegenerateAlignment, apply_similarity, umeyama
from semmap.geometry.se3 import invert, rotation_angle
from semmap.types import Trajectory

ALIGNMENTS = ("se3", "sim3", "none")


class TrajectoryEvaluationError(SemmapError):
    """The two trajectories cannot be compared (no overlap in time, too few pairs to align)."""


@dataclass
class Association:
    """Matched pose pairs: est_index (M,) and ref_index (M,) into the two trajectories."""

    est_index: np.ndarray
    ref_index: np.ndarray

    def __len__(self) -> int:
        return int(self.est_index.size)


def associate(est: Trajectory, ref: Trajectory, max_dt: float = 0.01) -> Association:
    """Each pose of the shorter trajectory to the nearest-in-time pose of the longer, within max_dt (as evo)."""
    est_t, ref_t = est.timestamps.numpy(), ref.timestamps.numpy()
    if len(est) <= len(ref):  # evo starts from the estimate unless the reference is strictly shorter
        match = nearest_indices(est_t, ref_t, max_dt)
        keep = np.nonzero(match >= 0)[0]
        return Association(keep, match[keep])
    match = nearest_indices(ref_t, est_t, max_dt)
    keep = np.nonzero(match >= 0)[0]
    return Association(match[keep], keep)


def align(est_T: Tensor, ref_T: Tensor, mode: str = "se3") -> tuple[Tensor, Tensor, Tensor, float]:
    """Matched poses est (M,4,4), ref (M,4,4) -> aligned est (M,4,4), R (3,3), t (3,), scale."""
    if mode not in ALIGNMENTS:
        raise TrajectoryEvaluationError(f"align must be one of {', '.join(ALIGNMENTS)}, got {mode!r}")
    if mode == "none":
        return est_T.clone(), torch.eye(3, dtype=torch.float64), torch.zeros(3, dtype=torch.float64), 1.0
    try:
        R, t, s = umeyama(est_T[:, :3, 3], ref_T[:, :3, 3], with_scale=mode == "sim3")
    except DegenerateAlignment as error:
        raise TrajectoryEvaluationError(f"cannot align the trajectories: {error}") from None
    return apply_similarity(est_T, R, t, s), R, t, s


def statistics(errors: np.ndarray, prefix: str) -> dict[str, float]:
    """rmse, mean, median, std, min, max (evo's statistics) of a vector of errors."""
    e = np.asarray(errors, dtype=np.float64)
    return {f"{prefix}_rmse": float(np.sqrt(np.mean(e ** 2))), f"{prefix}_mean": float(np.mean(e)),
            f"{prefix}_median": float(np.median(e)), f"{prefix}_std": float(np.std(e)),
            f"{prefix}_min": float(np.min(e)), f"{prefix}_max": float(np.max(e))}


def ate_errors(est_T: Tensor, ref_T: Tensor) -> np.ndarray:
    """Translation error (M,) of matched, aligned poses (M,4,4)."""
    return (est_T[:, :3, 3] - ref_T[:, :3, 3]).norm(dim=-1).numpy()


def rpe_errors(est_T: Tensor, ref_T: Tensor, delta: int = 1) -> tuple[np.ndarray, np.ndarray]:
    """Relative pose errors over pairs (i, i+delta) of consecutive matched poses -> translation (m), rotation (deg).

    E_i = (Q_i^-1 Q_j)^-1 (P_i^-1 P_j) as in the TUM benchmark and evo (non-overlapping pairs 0, d, 2d, ...).
    """
    ids = np.arange(0, est_T.shape[0], delta)
    i, j = ids[:-1], ids[1:]
    if i.size == 0:
        raise TrajectoryEvaluationError(f"RPE with delta {delta} needs more than {delta} matched poses")
    Q = invert(ref_T[i]) @ ref_T[j]
    P = invert(est_T[i]) @ est_T[j]
    E = invert(Q) @ P
    return E[:, :3, 3].norm(dim=-1).numpy(), torch.rad2deg(rotation_angle(E[:, :3, :3])).numpy()


@dataclass
class TrajectoryComparison:
    """The matched poses after alignment, the per-pose errors and the report block."""

    report: dict
    timestamps: np.ndarray  # (M,) estimate stamps of the matched poses
    est_aligned: Tensor  # (M,4,4)
    ref: Tensor  # (M,4,4)
    ate: np.ndarray  # (M,) metres
    rpe_trans: np.ndarray  # (Q,) metres
    rpe_rot: np.ndarray  # (Q,) degrees


def compare_trajectories(est: Trajectory, ref: Trajectory, align_mode: str = "se3", max_dt: float = 0.01,
                         delta: int = 1) -> TrajectoryComparison:
    """Associate, align, and measure ATE and RPE of `est` against `ref`."""
    if int(delta) != delta or delta < 1:
        raise TrajectoryEvaluationError(f"RPE delta must be a whole number of frames >= 1, got {delta}")
    pairs = associate(est, ref, max_dt)
    if len(pairs) == 0:
        e0, e1 = float(est.timestamps[0]), float(est.timestamps[-1])
        r0, r1 = float(ref.timestamps[0]), float(ref.timestamps[-1])
        raise TrajectoryEvaluationError(
            f"no estimate pose lies within {max_dt} s of a reference pose (estimate {e0:.3f}..{e1:.3f} s, "
            f"reference {r0:.3f}..{r1:.3f} s): the trajectories do not overlap in time")
    est_T, ref_T = est.T_wc[pairs.est_index], ref.T_wc[pairs.ref_index]
    aligned, R, t, s = align(est_T, ref_T, align_mode)
    ate = ate_errors(aligned, ref_T)
    rpe_t, rpe_r = rpe_errors(aligned, ref_T, int(delta))
    matched_est = np.unique(pairs.est_index).size
    report = {**statistics(ate, "ate"), "ate_sse": float(np.sum(ate ** 2)),
              "rpe_trans_rmse": float(np.sqrt(np.mean(rpe_t ** 2))), "rpe_trans_mean": float(np.mean(rpe_t)),
              "rpe_rot_rmse_deg": float(np.sqrt(np.mean(rpe_r ** 2))), "rpe_rot_mean_deg": float(np.mean(rpe_r)),
              "rpe_delta_frames": int(delta), "matched": len(pairs), "unmatched": len(est) - matched_est,
              "estimate_poses": len(est), "reference_poses": len(ref), "align": align_mode,
              "scale": float(s), "max_dt": float(max_dt),
              "alignment": {"R": R.tolist(), "t": t.tolist(), "s": float(s)}}
    return TrajectoryComparison(report, est.timestamps.numpy()[pairs.est_index], aligned, ref_T, ate, rpe_t, rpe_r)


def pooled_report(comparisons: list[TrajectoryComparison]) -> dict:
    """ATE and RPE statistics over the poses of several separately aligned pieces (scenes, segments)."""
    ate = np.concatenate([c.ate for c in comparisons])
    rpe_t = np.concatenate([c.rpe_trans for c in comparisons])
    rpe_r = np.concatenate([c.rpe_rot for c in comparisons])
    return {**statistics(ate, "ate"), "ate_sse": float(np.sum(ate ** 2)),
            "rpe_trans_rmse": float(np.sqrt(np.mean(rpe_t ** 2))), "rpe_trans_mean": float(np.mean(rpe_t)),
            "rpe_rot_rmse_deg": float(np.sqrt(np.mean(rpe_r ** 2))), "rpe_rot_mean_deg": float(np.mean(rpe_r)),
            "matched": sum(c.report["matched"] for c in comparisons),
            "unmatched": sum(c.report["unmatched"] for c in comparisons)}


def evaluate_trajectory(est: Trajectory, ref: Trajectory, align_mode: str = "se3", max_dt: float = 0.01,
                        delta: int = 1) -> dict:
    """The report block of `compare_trajectories`."""
    return compare_trajectories(est, ref, align_mode, max_dt, delta).report

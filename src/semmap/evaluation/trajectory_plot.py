"""The trajectory figure: both paths from the top, each axis over time, and the ATE along the path."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from semmap.evaluation.figures import plt, save_figure
from semmap.evaluation.trajectory import TrajectoryComparison

AXES = "xyz"


def top_view_axes(points: np.ndarray) -> tuple[int, int]:
    """The two world axes with the largest spread of the reference positions (N,3): a view from 'above'."""
    spread = points.max(0) - points.min(0) if len(points) else np.ones(3)
    a, b = sorted(np.argsort(spread)[-2:].tolist())
    return a, b


def plot_trajectory_comparison(comparison: TrajectoryComparison, path: str | Path, title: str = "") -> Path:
    """2x3 PNG: top view of estimate and reference, top view coloured by ATE, ATE over time; x, y, z over time."""
    est = comparison.est_aligned[:, :3, 3].numpy()
    ref = comparison.ref[:, :3, 3].numpy()
    t = comparison.timestamps - comparison.timestamps[0]
    ate = comparison.ate
    a, b = top_view_axes(ref)
    fig, axes = plt.subplots(2, 3, figsize=(15, 8.5))
    ax = axes[0, 0]
    ax.plot(ref[:, a], ref[:, b], "-", color="0.35", lw=1.5, label="reference")
    ax.plot(est[:, a], est[:, b], "-", color="tab:blue", lw=1.0, label=f"estimate ({comparison.report['align']})")
    ax.plot(ref[:1, a], ref[:1, b], "o", color="0.35", ms=5)
    ax.set(xlabel=f"{AXES[a]} (m)", ylabel=f"{AXES[b]} (m)", title="top view")
    ax.set_aspect("equal", adjustable="datalim")
    ax.legend(fontsize=8)
    ax = axes[0, 1]
    ax.plot(ref[:, a], ref[:, b], "-", color="0.8", lw=1.0)
    sc = ax.scatter(est[:, a], est[:, b], c=ate * 100, s=6, cmap="viridis")
    fig.colorbar(sc, ax=ax, label="ATE (cm)")
    ax.set(xlabel=f"{AXES[a]} (m)", ylabel=f"{AXES[b]} (m)", title="error along the path")
    ax.set_aspect("equal", adjustable="datalim")
    ax = axes[0, 2]
    ax.plot(t, ate * 100, "-", color="tab:red", lw=1.0)
    rmse = comparison.report["ate_rmse"] * 100
    ax.axhline(rmse, color="k", ls="--", lw=0.8, label=f"RMSE {rmse:.3f} cm")
    ax.set(xlabel="time (s)", ylabel="ATE (cm)", title="translation error over time")
    ax.legend(fontsize=8)
    for k, ax in enumerate(axes[1]):
        ax.plot(t, ref[:, k], "-", color="0.35", lw=1.5, label="reference")
        ax.plot(t, est[:, k], "-", color="tab:blue", lw=1.0, label="estimate")
        ax.set(xlabel="time (s)", ylabel=f"{AXES[k]} (m)", title=f"{AXES[k]} over time")
    axes[1, 0].legend(fontsize=8)
    r = comparison.report
    fig.suptitle((title + "\n" if title else "") +
                 f"ATE RMSE {r['ate_rmse']:.6f} m, RPE {r['rpe_trans_rmse']:.6f} m / {r['rpe_rot_rmse_deg']:.4f} deg "
                 f"per {r['rpe_delta_frames']} frame(s), {r['matched']} matched, {r['unmatched']} unmatched",
                 fontsize=10)
    fig.tight_layout()
    return save_figure(fig, path)

"""task=trajectory: ATE / RPE of an estimated trajectory file against a reference, report.json, a figure, and the
estimate moved by the alignment (aligned_estimate.tum, which evo and our own tools read)."""

from __future__ import annotations

from pathlib import Path

import torch
from omegaconf import DictConfig

from semmap.evaluation.trajectory import compare_trajectories
from semmap.evaluation.trajectory_plot import plot_trajectory_comparison
from semmap.formats.trajectory import read_trajectory, write_tum
from semmap.geometry.alignment import apply_similarity
from semmap.types import Trajectory
from semmap.utils.io import write_json_atomic


def format_summary(report: dict) -> str:
    """A few readable lines of the report; the first says which alignment was used (evo aligns only when asked)."""
    how = {"none": "none (the estimate as it is)", "se3": "se3 (rotation and translation, Umeyama)",
           "sim3": "sim3 (rotation, translation and scale, Umeyama)"}[report["align"]]
    return "\n".join([
        f"alignment: {how}" + (f", scale {report['scale']:.6f}" if report["align"] == "sim3" else ""),
        f"matched {report['matched']} pose pair(s) within {report['max_dt']} s, {report['unmatched']} estimate "
        "pose(s) unmatched",
        f"ATE (m): rmse {report['ate_rmse']:.6f}  mean {report['ate_mean']:.6f}  median {report['ate_median']:.6f}  "
        f"std {report['ate_std']:.6f}  min {report['ate_min']:.6f}  max {report['ate_max']:.6f}",
        f"RPE per {report['rpe_delta_frames']} frame(s): translation rmse {report['rpe_trans_rmse']:.6f} m, "
        f"rotation rmse {report['rpe_rot_rmse_deg']:.6f} deg",
    ])


def run(cfg: DictConfig, output_dir: Path) -> dict:
    est = read_trajectory(cfg.est, cfg.est_format, float(cfg.fps))
    ref = read_trajectory(cfg.ref, cfg.ref_format, float(cfg.fps))
    comparison = compare_trajectories(est, ref, str(cfg.align), float(cfg.max_dt), int(cfg.rpe_delta))
    report = {"est": str(cfg.est), "ref": str(cfg.ref), **comparison.report}
    figure = plot_trajectory_comparison(comparison, output_dir / "trajectory.png",
                                        title=f"{Path(cfg.est).name} vs {Path(cfg.ref).name}")
    report["figure"] = figure.name
    a = report["alignment"]
    moved = apply_similarity(est.T_wc, torch.tensor(a["R"], dtype=torch.float64),
                             torch.tensor(a["t"], dtype=torch.float64), float(a["s"]))
    report["aligned_estimate"] = write_tum(output_dir / "aligned_estimate.tum", Trajectory(est.timestamps, moved)).name
    write_json_atomic(output_dir / "report.json", report)
    print(format_summary(report))
    print(f"report: {output_dir / 'report.json'}")
    return report
